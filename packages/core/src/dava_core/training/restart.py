"""Restart a fit whose attention heads have not found the bottle after a few epochs.

Some initialisations of the attention family never learn where the bottle is: the heads settle
on static parts of the image in the first epochs and stay there, and such a model cannot tell
picking from dragging however long it trains (seed 1 of the quick recipe at 02aedea: the
bottle's R^2 from the heads' coordinates, ``attention/object_r2``, was 0.00 after 10 epochs and
0.02 after 100, picking 0/30; seeds 0 and 2 were at 0.18 and 0.55 after 10 epochs).

:class:`ObjectFoundCheck` measures that probe (:func:`dava_core.analysis.attention_targets.
probe_metrics`, on the dataset's training and validation episodes; no evaluation layout is
used) once, after ``epoch`` epochs, and stops the fit when it is below ``min_r2``.
:func:`dava_core.training.train.fit_model` then starts again from a new initialisation
(``trainer.restart_check_epoch``, ``trainer.restart_min_object_r2``, ``trainer.max_restarts``).
The cost of a restart is ``epoch`` epochs; a fit that passes the check is unchanged.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import lightning as L
import torch

# attempt k of a fit seeded `seed` is seeded seed + RESTART_SEED_STRIDE * k: far from the
# seeds a sweep uses (0, 1, 2, ...), so a restart of seed 0 never repeats seed 1's fit
RESTART_SEED_STRIDE = 1000
ATTEMPT_FILE = "restart.json"


def attempt_seed(seed: int, attempt: int) -> int:
    """The seed of attempt ``attempt`` (0 = the first) of a fit seeded ``seed``."""
    if attempt < 0:
        raise ValueError(f"attempt must be >= 0, got {attempt}")
    return int(seed) + RESTART_SEED_STRIDE * int(attempt)


def write_attempt(out_dir: Path, attempt: int) -> None:
    """Record in ``out_dir/restart.json`` that the fit there is at ``attempt`` (a resumed fit
    goes on with it, :func:`read_attempt`)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".{ATTEMPT_FILE}.tmp"
    tmp.write_text(json.dumps({"attempt": int(attempt)}))
    tmp.replace(out_dir / ATTEMPT_FILE)  # never a half-written file


def read_attempt(out_dir: Path) -> int:
    """The attempt recorded by :func:`write_attempt` in ``out_dir`` (0 when none is)."""
    path = out_dir / ATTEMPT_FILE
    if not path.exists():
        return 0
    try:
        return int(json.loads(path.read_text())["attempt"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a restart record ({exc}); delete it to resume from "
                         "attempt 0") from exc


class ObjectFoundCheck(L.Callback):
    """After ``epoch`` training epochs, stop the fit when the heads' ``attention/object_r2`` on
    the dataset at ``data_path`` is below ``min_r2``; :attr:`failed` then says so and
    :attr:`object_r2` holds the value. A model without attention coordinates passes (nothing to
    check; a warning says so)."""

    def __init__(self, data_path: str, epoch: int, min_r2: float, max_episodes: int = 48) -> None:
        if epoch < 1:
            raise ValueError(f"epoch must be >= 1, got {epoch}")
        from dava_sim.dataset import read_dataset

        from dava_core.analysis.attention_targets import available_targets, probe_episodes

        self.episodes = probe_episodes(read_dataset(data_path), max_episodes)
        if len(self.episodes) < 3 or not available_targets(self.episodes):
            raise ValueError(f"{data_path}: the restart check needs >= 3 episodes with the "
                             "privileged object projections (re-collect with `dava-collect`), "
                             "or set trainer.restart_check_epoch=0")
        self.epoch = int(epoch)
        self.min_r2 = float(min_r2)
        self.object_r2: float | None = None
        self.failed = False

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: torch.nn.Module) -> None:
        if trainer.sanity_checking or trainer.current_epoch + 1 != self.epoch:
            return
        from dava_core.analysis.attention_targets import NoAttentionError, probe_metrics

        was_training = pl_module.training
        try:
            with torch.autocast(pl_module.device.type, enabled=False):
                r2 = probe_metrics(pl_module, self.episodes).get("attention/object_r2")
        except NoAttentionError:
            warnings.warn(f"{type(pl_module.model).__name__} has no attention coordinates: the "
                          "restart check passes it", stacklevel=1)
            return
        finally:
            pl_module.train(was_training)
        if r2 is None:  # the dataset has no object projection: nothing to judge
            return
        self.object_r2 = float(r2)
        if self.object_r2 < self.min_r2:
            self.failed = True
            trainer.should_stop = True
