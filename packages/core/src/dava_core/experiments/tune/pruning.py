"""The Lightning side of a trial: the pruning callback and the rollout objective."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import optuna

from dava_core.experiments import tracking as tr
from dava_core.experiments.pipeline import evaluate_from_config, policy_from_config

from .spec import SUCCESS_RATE, TuneError


def _pruning_callback_cls() -> type:
    from lightning.pytorch.callbacks import Callback

    class PruningCallback(Callback):
        """Report ``monitor`` (times ``sign``) to the trial after every validation epoch and
        raise :class:`optuna.TrialPruned` when the study's pruner says so."""

        def __init__(self, trial: optuna.Trial, monitor: str, sign: float = 1.0) -> None:
            self.trial, self.monitor, self.sign = trial, monitor, sign
            self.epochs = 0

        def on_train_epoch_end(self, trainer: Any, pl_module: Any) -> None:
            self.epochs = trainer.current_epoch + 1

        def on_validation_end(self, trainer: Any, pl_module: Any) -> None:
            if trainer.sanity_checking:
                return
            value = trainer.callback_metrics.get(self.monitor)
            if value is None:
                raise TuneError(f"pruning metric {self.monitor!r} was not logged; logged: "
                                f"{', '.join(sorted(trainer.callback_metrics)) or 'none'} "
                                "(no validation episodes in the dataset?)")
            epoch = int(trainer.current_epoch)
            self.trial.report(self.sign * float(value), step=epoch)
            if self.trial.should_prune():
                self.epochs = epoch + 1
                raise optuna.TrialPruned(f"pruned at epoch {epoch} "
                                         f"({self.monitor}={float(value):.5g})")

    return PruningCallback


def PruningCallback(trial: optuna.Trial, monitor: str, sign: float = 1.0) -> Any:  # noqa: N802
    """A Lightning callback (class built lazily: importing this module stays cheap)."""
    return _pruning_callback_cls()(trial, monitor, sign)


def rollout_objective(cfg: Any, ckpt: Path, metric: str, out_dir: Path) -> dict[str, float]:
    """The composed ``eval.*`` protocol on ``ckpt``; returns the success metrics plus
    ``success/rate`` (mean over motions)."""
    policy, image_size = policy_from_config(cfg, ckpt)
    result = evaluate_from_config(cfg, policy, image_size, out_dir, videos=0)
    metrics = tr.success_metrics(result.counts())
    rates = [metrics[tr.success_metric(m, "rate")] for m in cfg.eval.motions]
    metrics[SUCCESS_RATE] = float(sum(rates) / len(rates))
    return metrics
