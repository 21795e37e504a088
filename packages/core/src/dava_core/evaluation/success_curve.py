"""The closed-loop success curve: a small rollout evaluation every K training epochs.

Losses say little about whether a model can do the task; this callback runs the model being
trained closed loop on the first few layouts per motion of the *selection* set
(:mod:`dava_core.evaluation.layout_sets`: the sampler of the dataset's val split; never the
test layouts) and logs, at
step = epoch, into the run's logger::

    val_success/<motion>/rate     successes / trials at this epoch
    val_success/<motion>/count

``dava-report`` draws these beside the loss curves: the figure that shows when success
appears, and so sizes every preset. The same numbers are kept in :attr:`history`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import lightning as L
import torch
from dava_sim.layouts import MOTIONS

from dava_core.evaluation.layout_sets import selection_layouts

METRIC_PREFIX = "val_success"


def success_curve_metric(motion: str, kind: str = "rate") -> str:
    return f"{METRIC_PREFIX}/{motion}/{kind}"


class SuccessCurveCallback(L.Callback):
    """Every ``every_n_epochs`` epochs (and after the last), evaluate the model closed loop on
    the first ``trials_per_motion`` selection layouts per motion and log the success rates.

    ``horizon_margin``: as the evaluation's (rollout steps = margin x demonstration length).
    """

    def __init__(self, every_n_epochs: int, trials_per_motion: int = 10,
                 motions: Sequence[str] = MOTIONS, collection_seed: int = 0,
                 image_size: tuple[int, int] = (64, 64), horizon_margin: float = 1.2) -> None:
        if every_n_epochs < 1 or trials_per_motion < 1:
            raise ValueError(f"every_n_epochs ({every_n_epochs}) and trials_per_motion "
                             f"({trials_per_motion}) must be >= 1")
        unknown = [m for m in motions if m not in MOTIONS]
        if unknown:
            raise ValueError(f"unknown motion(s) {unknown}; valid: {', '.join(MOTIONS)}")
        self.every = int(every_n_epochs)
        self.trials = int(trials_per_motion)
        self.motions = list(motions)
        self.layouts = selection_layouts(collection_seed, self.trials, self.motions)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.horizon_margin = float(horizon_margin)
        self.history: list[dict[str, float]] = []

    def _due(self, trainer: L.Trainer) -> bool:
        done = trainer.current_epoch + 1
        return done % self.every == 0 or done >= (trainer.max_epochs or 0)

    def evaluate(self, pl_module: Any) -> dict[str, float]:
        """Success counts and rates of ``pl_module`` as it is now (train mode restored)."""
        from dava_core.evaluation.policy import ModelPolicy
        from dava_core.evaluation.rollout import default_horizon, evaluate

        was_training = pl_module.training
        out: dict[str, float] = {}
        try:
            policy = ModelPolicy(pl_module, pl_module.device)
            with torch.autocast(pl_module.device.type, enabled=False):
                for m in self.motions:
                    r = evaluate(policy, self.layouts[m], m,
                                 horizon=default_horizon(m, self.horizon_margin),
                                 batch_size=self.trials, progress=False,
                                 image_size=self.image_size)
                    k, n = r.counts()[m]
                    out[success_curve_metric(m, "count")] = float(k)
                    out[success_curve_metric(m, "rate")] = k / n
        finally:
            pl_module.train(was_training)
        return out

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: Any) -> None:
        if trainer.sanity_checking or not self._due(trainer):
            return
        metrics = self.evaluate(pl_module)
        # step = Lightning's epoch index, as the per-epoch losses, so the curves line up
        epoch = trainer.current_epoch
        self.history.append({"epoch": float(epoch), **metrics})
        for logger in trainer.loggers:
            logger.log_metrics({**metrics, "epoch": float(epoch)}, step=epoch)
        rates = "  ".join(f"{m} {int(metrics[success_curve_metric(m, 'count')])}/{self.trials}"
                          for m in self.motions)
        print(f"val_success after epoch {epoch + 1}: {rates}", flush=True)
