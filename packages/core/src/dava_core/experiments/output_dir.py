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

import os
import socket
from pathlib import Path

from dava_core.experiments.cells import owner_id, parse_owner, pid_alive

OWNER_FILE = "owner.txt"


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
