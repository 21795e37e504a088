"""One dava-train process per output folder: a folder held by another live process is
refused before anything runs; a dead or finished owner's folder is taken over."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from dava_core.experiments import cells
from dava_core.experiments.output_dir import OWNER_FILE, OutputDirBusy, claim_output_dir

CLAIM_AND_HOLD = ("import sys, time; from pathlib import Path; "
                  "from dava_core.experiments.output_dir import claim_output_dir as c\n"
                  "try:\n    c(Path(sys.argv[1])); print('claimed', flush=True)\n"
                  "except Exception as e:\n    print('refused', type(e).__name__, flush=True)\n"
                  "time.sleep(float(sys.argv[2]))")


def test_fresh_folder_is_claimed_and_reclaimed_by_its_owner(tmp_path: Path) -> None:
    out = tmp_path / "outputs" / "run"
    claim_output_dir(out)
    assert (out / OWNER_FILE).read_text().strip() == cells.owner_id()
    claim_output_dir(out)  # the same process again (runs in one Python session): fine
    assert (out / OWNER_FILE).read_text().strip() == cells.owner_id()


def test_live_owner_refused_dead_owner_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = f"{socket.gethostname()}:{holder.pid}:0"
        (out / OWNER_FILE).write_text(live + "\n")
        with pytest.raises(OutputDirBusy, match=f"{out}.*{holder.pid}.*hydra.run.dir"):
            claim_output_dir(out)
        assert (out / OWNER_FILE).read_text().strip() == live  # the owner's claim is kept
    finally:
        holder.kill()
        holder.wait()
    claim_output_dir(out)  # its owner is gone now
    assert (out / OWNER_FILE).read_text().strip() == cells.owner_id()
    (out / OWNER_FILE).write_text("garbled\n")
    claim_output_dir(out)
    assert (out / OWNER_FILE).read_text().strip() == cells.owner_id()


def test_two_processes_at_once_exactly_one_gets_the_folder(tmp_path: Path) -> None:
    out = tmp_path / "same-second"
    procs = [subprocess.Popen([sys.executable, "-c", CLAIM_AND_HOLD, str(out), "3"],
                              stdout=subprocess.PIPE, text=True) for _ in range(2)]
    lines = sorted(p.stdout.readline().strip() for p in procs)  # type: ignore[union-attr]
    for p in procs:
        p.kill()
        p.wait()
    assert lines == ["claimed", "refused OutputDirBusy"]
