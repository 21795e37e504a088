"""One ``dava-train`` process per output folder.

Hydra names a run's folder by the second it starts (``outputs/<preset>/<model>-s<seed>/<time>``,
and a sweep's by the second the sweep starts). Two runs of one model and seed launched in the
same second, from a script or two shells, would share it: each would overwrite the other's
``checkpoints/last.ckpt`` and evaluate whichever was written last. :func:`claim_output_dir`
marks the folder as this process's (``owner.txt``: ``host:pid:start``) and refuses a folder whose
owner is another live process, before any run is recorded. A folder left by a finished or dead
process (the same ``hydra.run.dir`` given again) is taken over.
"""

from __future__ import annotations

import logging
import os
import socket
from pathlib import Path
from typing import Any

from dava_core.experiments.cells import owner_id, parse_owner, pid_alive

OWNER_FILE = "owner.txt"
_RUN_LOG = "_dava_run_log"  # marks the log handler record_hydra_run adds


class OutputDirBusy(RuntimeError):
    """The output folder belongs to another live process."""


def _live_owner(text: str) -> str | None:
    """``text`` (an owner id) if it names another process that is still alive on this host."""
    parsed = parse_owner(text)
    if parsed is None:
        return None  # garbled: no owner to protect
    host, pid = parsed
    if host != socket.gethostname() or pid == os.getpid():
        return None  # another host's folder copied here, or this process's own
    return text.strip() if pid_alive(pid) else None


def claim_output_dir(path: Path) -> None:
    """Make ``path`` (created if missing) this process's output folder.

    Raises :class:`OutputDirBusy` naming the folder, its owner and the fix when another live
    process holds it. The claim is created exclusively, so of two processes that try at the
    same moment exactly one gets the folder."""
    path.mkdir(parents=True, exist_ok=True)
    marker = path / OWNER_FILE
    me = owner_id()
    for _ in range(2):
        try:
            fd = os.open(marker, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            owner = marker.read_text() if marker.is_file() else ""
            # An empty marker is a claim being written right now by another process.
            live = _live_owner(owner) if owner.strip() else "a process starting now"
            if live:
                raise OutputDirBusy(
                    f"output folder {path} is in use by another dava-train ({live}): two runs "
                    "started in the same second get the same folder. Start this one again a "
                    "second later, or give it its own folder with hydra.run.dir=<path>"
                ) from None
            marker.unlink(missing_ok=True)  # a finished or dead owner's: take it over
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me + "\n")
        return
    raise OutputDirBusy(f"output folder {path}: could not claim {marker} (another process keeps "
                        "taking it); give this run its own folder with hydra.run.dir=<path>")


def record_hydra_run(path: Path, cfg: Any) -> None:
    """Write what Hydra itself would have written into the run's folder ``path``: its
    ``.hydra/`` (``config.yaml`` = ``cfg``, the job's config; ``hydra.yaml``;
    ``overrides.yaml``) and the job's log file (Hydra's ``file`` handler, which the primary
    config leaves unopened and off the root logger: every log record from now on). Called after
    :func:`claim_output_dir`, so that a refused process leaves the owner's record untouched.
    Nothing happens when not run under ``@hydra.main``."""
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    if not HydraConfig.initialized():
        return
    hydra_cfg = HydraConfig.instance().cfg  # {"hydra": ...}
    hc = hydra_cfg.hydra
    record = path / ".hydra"
    record.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, record / "config.yaml")
    OmegaConf.save(hydra_cfg, record / "hydra.yaml")
    OmegaConf.save(hc.overrides.task, record / "overrides.yaml")

    root = logging.getLogger()
    for old in [h for h in root.handlers if getattr(h, _RUN_LOG, False)]:
        root.removeHandler(old)  # a previous job's, in a launcher process that runs several
        old.close()
    spec = OmegaConf.select(hc, "job_logging.handlers.file")
    if spec is None:
        return  # a job_logging without a log file
    handler = logging.FileHandler(spec.filename)
    setattr(handler, _RUN_LOG, True)
    handler.setFormatter(logging.Formatter(hc.job_logging.formatters[spec.formatter].format))
    root.addHandler(handler)
