"""Restart a fit that a cheap early check says cannot succeed.

Some initialisations of the attention family never learn where the bottle is: the heads settle
on static parts of the image in the first epochs and stay there, and such a model cannot tell
picking from dragging however long it trains (seed 1 of the quick recipe at 02aedea: the
bottle's R^2 from the heads' coordinates, ``attention/object_r2``, was 0.00 after 10 epochs and
0.02 after 100, picking 0/30; seeds 0 and 2 were at 0.18 and 0.55 after 10 epochs).

A :class:`RestartCheck` measures one number once, after ``epoch`` epochs, and stops the fit when
it is below ``minimum``; :func:`dava_core.training.train.fit_model` then starts again from a new
initialisation, seeded :func:`attempt_seed` (``trainer.restart_check_epoch``,
``trainer.max_restarts``). The cost of a restart is ``epoch`` epochs; a fit that passes is
unchanged. The check the Hydra app uses is the attention probe's
(:class:`dava_core.analysis.attention_targets.ObjectFoundCheck`, with
``trainer.restart_min_object_r2``); training knows only this interface.
"""

from __future__ import annotations

import json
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


class RestartCheck(L.Callback):
    """After ``epoch`` training epochs, :meth:`measure` the module once; below ``minimum`` the
    fit stops and :attr:`failed` says so (:attr:`value` holds the number, None when the check
    did not apply)."""

    name = "check"

    def __init__(self, epoch: int, minimum: float) -> None:
        if epoch < 1:
            raise ValueError(f"epoch must be >= 1, got {epoch}")
        self.epoch = int(epoch)
        self.minimum = float(minimum)
        self.value: float | None = None
        self.failed = False

    def measure(self, pl_module: L.LightningModule) -> float | None:
        """The number to check (None: the check does not apply to this module)."""
        raise NotImplementedError

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or trainer.current_epoch + 1 != self.epoch:
            return
        was_training = pl_module.training
        try:
            with torch.autocast(pl_module.device.type, enabled=False):
                value = self.measure(pl_module)
        finally:
            pl_module.train(was_training)
        if value is None:
            return
        self.value = float(value)
        if self.value < self.minimum:
            self.failed = True
            trainer.should_stop = True
