"""Cell ownership: a live sweep's RUNNING cell is left alone, a dead one's is resumed, and two
real sweeps started together on one sqlite store train every cell exactly once."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dava_core.experiments import cells
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr

CFG = {"model": {"name": "passive_single"}, "seed": 0, "trainer": {"lr": 1e-3}}
BIN = Path(sys.executable).parent


def _tags(owner: str, age_s: float) -> dict[str, str]:
    return {cells.TAG_OWNER: owner, cells.TAG_HEARTBEAT: f"{time.time() - age_s:.3f}"}


def test_owner_alive_by_heartbeat_and_pid() -> None:
    host = socket.gethostname()
    parent = f"{host}:{os.getppid()}:0"  # a live process that is not this one
    assert cells.owner_alive(_tags(parent, 1.0))
    assert not cells.owner_alive(_tags(parent, cells.STALE_AFTER_S + 5))  # stale heartbeat
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    assert not cells.owner_alive(_tags(f"{host}:{dead}:0", 1.0))  # its pid is gone
    assert cells.owner_alive(_tags("elsewhere:1:0", 1.0))  # another host: heartbeat only
    assert not cells.owner_alive(_tags(cells.owner_id(), 1.0))  # this process's old attempt
    assert not cells.owner_alive({})  # a run from before ownership: dead
    assert not cells.owner_alive({cells.TAG_OWNER: "garbled", cells.TAG_HEARTBEAT: "x"})


def test_live_cell_is_left_alone_dead_one_resumed(tracking_uri: str) -> None:
    client = tr.connect(tracking_uri)
    cell = cells.open_cell(client, "own", model="passive_single", seed=0, cfg=CFG)
    assert cell.action == "new"
    tags = client.get_run(cell.run_id).data.tags
    assert tags[cells.TAG_OWNER] == cells.owner_id() and float(tags[cells.TAG_HEARTBEAT]) > 0
    # another live process owns it now (the launching shell, with a fresh heartbeat)
    other = f"{socket.gethostname()}:{os.getppid()}:0"
    client.set_tag(cell.run_id, cells.TAG_OWNER, other)
    client.set_tag(cell.run_id, cells.TAG_HEARTBEAT, f"{time.time():.3f}")
    busy = cells.open_cell(client, "own", model="passive_single", seed=0, cfg=CFG)
    assert (busy.action, busy.run_id, busy.owner) == ("busy", cell.run_id, other)
    assert client.get_run(cell.run_id).data.tags[cells.TAG_OWNER] == other  # untouched
    # its heartbeat goes stale: the cell is resumed and taken over
    client.set_tag(cell.run_id, cells.TAG_HEARTBEAT, f"{time.time() - 1000:.3f}")
    taken = cells.open_cell(client, "own", model="passive_single", seed=0, cfg=CFG)
    assert (taken.action, taken.run_id) == ("resume", cell.run_id)
    assert client.get_run(cell.run_id).data.tags[cells.TAG_OWNER] == cells.owner_id()
    exp = client.get_experiment_by_name("own").experiment_id
    assert len(client.search_runs([exp])) == 1


def test_a_dead_run_of_another_commit_is_not_continued(tracking_uri: str) -> None:
    """A killed cell is resumed only by the commit that started it: a sweep at another commit
    starts the cell anew and marks the old run KILLED, saying why; nothing is deleted."""
    client = tr.connect(tracking_uri)
    old = cells.open_cell(client, "commits", model="passive_single", seed=0, cfg=CFG)
    client.set_tag(old.run_id, tr.TAG_GIT_COMMIT, "0" * 40)  # started by other code
    client.set_terminated(old.run_id, status="KILLED")
    cell = cells.open_cell(client, "commits", model="passive_single", seed=0, cfg=CFG)
    assert cell.action == "new" and cell.run_id != old.run_id
    run = client.get_run(old.run_id)
    assert run.info.status == "KILLED"
    assert run.data.tags[cells.TAG_NOT_RESUMED].startswith(f"started by commit {'0' * 40}")
    # the new run, killed in turn, is resumed by this same commit
    client.set_terminated(cell.run_id, status="KILLED")
    again = cells.open_cell(client, "commits", model="passive_single", seed=0, cfg=CFG)
    assert (again.action, again.run_id) == ("resume", cell.run_id)
    exp = client.get_experiment_by_name("commits").experiment_id
    assert len(client.search_runs([exp], run_view_type=3)) == 2


def test_a_cell_run_names_its_source_in_mlflow_own_tags(tracking_uri: str) -> None:
    """The UI's Source and Version columns read MLflow's standard tags: the entry point and
    the commit of the checkout that holds this code."""
    client = tr.connect(tracking_uri)
    cell = cells.open_cell(client, "src", model="passive_single", seed=0, cfg=CFG)
    tags = client.get_run(cell.run_id).data.tags
    commit, dirty = tr.git_state()
    assert tags["mlflow.source.name"] == "dava-train"
    assert tags["mlflow.source.type"] == "LOCAL"
    assert tags["mlflow.source.git.commit"] == commit
    assert tags[tr.TAG_GIT_DIRTY] == str(dirty).lower()


def test_heartbeat_refreshes_until_the_run_ends(tracking_uri: str) -> None:
    client = tr.connect(tracking_uri)
    cell = cells.open_cell(client, "beat", model="passive_single", seed=0, cfg=CFG)
    first = float(client.get_run(cell.run_id).data.tags[cells.TAG_HEARTBEAT])
    with cells.run_guard(client, cell.run_id, heartbeat_s=0.2):
        time.sleep(1.0)
        during = float(client.get_run(cell.run_id).data.tags[cells.TAG_HEARTBEAT])
    assert during > first
    ended = float(client.get_run(cell.run_id).data.tags[cells.TAG_HEARTBEAT])
    time.sleep(0.6)
    assert float(client.get_run(cell.run_id).data.tags[cells.TAG_HEARTBEAT]) == ended
    assert client.get_run(cell.run_id).info.status == "FINISHED"


@pytest.mark.slow
def test_two_sweeps_started_together_train_each_cell_once(tmp_path: Path) -> None:
    """Two identical multiruns (two cells, one job at a time each) on one store, started at the
    same moment: every cell has exactly one run, FINISHED, trained by exactly one sweep; the
    other sweep skipped it (FINISHED) or left it alone (busy)."""
    from dava_sim.collect import CollectConfig, collect

    collect(CollectConfig(out=tmp_path / "data" / "smoke.h5", limit=1, val_per_motion=1,
                          image_size=32, motions=("picking",)), progress=False)
    env = {**os.environ, "DAVA_HOME": str(tmp_path), "MUJOCO_GL": "egl", "HYDRA_FULL_ERROR": "0"}
    env.pop("MLFLOW_TRACKING_URI", None)
    tr.connect(f"sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}")  # tables exist before both
    models = ["passive_single", "vanilla_fcn"]

    def sweep(k: int) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [str(BIN / "dava-train"), "--multirun", "--config-dir", str(dc.sweeps_dir()),
             "--config-name", "table1", "experiment=smoke", f"model={','.join(models)}",
             "seed=0", "hydra.launcher.n_jobs=1", "eval.motions=[picking]",
             "eval.trials_per_motion=1", "eval.horizon_margin=0.2", "eval.record_videos=0",
             "eval.curve_every_n_epochs=0", "eval.attention_probe_every_n_epochs=0",
             "tracking.experiment=twice", f"hydra.sweep.dir={tmp_path / f'sweep{k}'}"],
            env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    procs = [sweep(0), sweep(1)]
    errs = [p.communicate(timeout=600)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-2000:] for e in errs]
    client = tr.connect(f"sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("twice").experiment_id
    runs = client.search_runs([exp], run_view_type=3)  # deleted ones too
    assert sorted(r.info.run_name for r in runs) == sorted(f"{m}-s0" for m in models)
    assert all(r.info.status == "FINISHED" for r in runs)
    for m in models:
        files = [f for k in (0, 1) for f in (tmp_path / f"sweep{k}").glob(f"*_{m}-s0/cell.txt")]
        acts = sorted(f.read_text().split()[0] for f in files)
        assert acts.count("new") == 1 and len(acts) == 2, (m, acts)
        assert set(acts) <= {"new", "busy", "skip"}, (m, acts)
