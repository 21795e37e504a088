"""The earlier training path against today's, side by side in one run, for the six models:
updates per second and seconds to a fixed validation loss, as ratios. Prints figures; asserts
nothing (the machines are noisy: compare the ratios of one run, not absolute times across runs).

Paths (each a few epochs of the quick preset, the table's own ``fit_from_config``, same seed,
validation every epoch, no success curve or probes):

* ``before``: the path up to 2026-12-17: deterministic algorithms with torch's NaN fill of every
  new buffer (``torch.utils.deterministic.fill_uninitialized_memory``), NCHW convolutions.
* ``no fill``: the fill off (``dava_core.training.train.no_uninitialised_fill``), nothing else:
  the trained weights must be the same bit for bit (printed).
* ``today``: no fill and channels_last convolutions in training and evaluation
  (``dava_core.models.encoder.in_conv_layout``): other rounding, so the weights differ in the
  last bits and the validation losses are printed side by side.
* ``tbptt``: today's path with truncated BPTT (``trainer.tbptt_steps``, ``--tbptt-steps``,
  dava_core.data.windows): every batch cut into windows, one update each, the recurrent state
  carried across. The same frames per epoch, more updates: "s to loss" is the figure to read.
* ``quick32``: today's path on the preset ``quick32``: the same demonstrations rendered at
  32x32 (``data/quick32.h5``), the attention family's FCNs at strides 2, 2, 1. The validation
  joint loss is over the same joints, so "s to loss" against a 64x64 path is the issue's
  "same validation loss in less CPU time".
* ``quick32 compiled``: ``quick32`` with the attention family's per-step cell (query, attention,
  LSTM update: ``VisuomotorAttentionModel._attend_and_update``, called once per step of the
  120-step loop) compiled by ``torch.compile`` (inductor, C++ on CPU, static shapes). The
  compile happens in the first epoch and is counted in its seconds; other rounding, so the
  validation losses are printed side by side. Models that do not call that cell (the passive
  variants, whose attention runs over all steps at once, and the baselines) run uncompiled on
  this path.

"s to loss": training seconds (validation excluded) until a path's validation joint loss first
comes within 1% of the reference path's final one (the first of ``--paths``, ``before`` by
default) (other rounding cannot be expected to hit it
exactly); ``-`` when it never does within the epochs.

Usage: .venv/bin/python benchmarks/bench_train_path.py [--models active_layered ...]
       [--epochs 3] [--threads 1] [--paths before "no fill" today tbptt quick32
       "quick32 compiled"]
       [--tbptt-steps 44] [--until-target MAX_EPOCHS]
       (the datasets first: `make collect` writes data/quick.h5 and quick32's data/quick32.h5)
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import dava_core.training.train as train_mod
import lightning as L
import torch
from dava_core.experiments.app_logging import tidy_library_logging
from dava_core.experiments.pipeline import fit_from_config
from dava_core.experiments.tune.trial_config import compose
from dava_core.models.encoder import conv_layout
from dava_core.models.model import VisuomotorAttentionModel
from dava_core.models.registry import table_models

PATHS = ("before", "no fill", "today", "tbptt", "quick32", "quick32 compiled")


class EpochClock(L.Callback):
    """Training seconds per epoch (validation taken out) and the validation loss after each."""

    def __init__(self) -> None:
        self.train_s: list[float] = []
        self.val_loss: list[float] = []
        self._val_s = 0.0

    def on_train_epoch_start(self, trainer, module) -> None:
        self._start, self._val_s = time.perf_counter(), 0.0

    def on_validation_start(self, trainer, module) -> None:
        self._val_start = time.perf_counter()

    def on_validation_end(self, trainer, module) -> None:
        self._val_s += time.perf_counter() - self._val_start
        if not trainer.sanity_checking:
            self.val_loss.append(float(trainer.callback_metrics["val/loss_joint"]))

    def on_train_epoch_end(self, trainer, module) -> None:
        self.train_s.append(time.perf_counter() - self._start - self._val_s)


@contextlib.contextmanager
def training_path(path: str):
    """The settings of ``path`` for the block."""
    with contextlib.ExitStack() as stack:
        if path == "before":  # keep torch's fill: fit_model's wrapper made a no-op
            stack.enter_context(mock.patch.object(train_mod, "no_uninitialised_fill",
                                                  contextlib.nullcontext))
        stack.enter_context(conv_layout(path in ("today", "tbptt", "quick32",
                                                 "quick32 compiled")))
        if path == "quick32 compiled":
            cell = VisuomotorAttentionModel._attend_and_update
            stack.enter_context(mock.patch.object(VisuomotorAttentionModel, "_attend_and_update",
                                                  torch.compile(cell, dynamic=False)))
            stack.callback(torch._dynamo.reset)  # no compiled code left for the next path
        yield


class StopAtTarget(EpochClock):
    """:class:`EpochClock` that ends the fit at the first validation loss within 1% of
    ``target``, or once the training seconds pass ``budget_s`` (the reference path's)."""

    def __init__(self, target: float, budget_s: float) -> None:
        super().__init__()
        self.target, self.budget_s = target, budget_s

    def on_validation_end(self, trainer, module) -> None:
        super().on_validation_end(trainer, module)
        if trainer.sanity_checking:  # before the first epoch
            return
        # train_s is appended at the epoch's end, after validation: count this epoch's time
        spent = sum(self.train_s) + time.perf_counter() - self._start - self._val_s
        if self.val_loss[-1] <= self.target * REACHED or spent >= self.budget_s:
            trainer.should_stop = True


def run(name: str, path: str, epochs: int, tbptt_steps: int,
        clock: EpochClock | None = None) -> tuple[EpochClock, int, dict[str, torch.Tensor]]:
    with tempfile.TemporaryDirectory() as tmp:
        windows = [f"trainer.tbptt_steps={tbptt_steps}"] if path == "tbptt" else []
        preset = "quick32" if path.startswith("quick32") else "quick"
        cfg = compose([f"experiment={preset}", f"model={name}", f"trainer.max_epochs={epochs}",
                       "trainer.val_every_n_epochs=1", "eval.curve_every_n_epochs=0",
                       "eval.attention_probe_every_n_epochs=0", *windows], Path(tmp))
        if not Path(cfg.data.path).exists():
            sys.exit(f"bench_train_path: no dataset at {cfg.data.path}; run `make collect` "
                     "(it writes data/quick.h5 and data/quick32.h5)")
        clock = clock or EpochClock()
        with training_path(path):
            _, trainer = fit_from_config(cfg, Path(tmp), logger=False, callbacks=[clock])
        weights = {k: v.detach().clone() for k, v in trainer.lightning_module.state_dict().items()}
        return clock, int(trainer.global_step), weights


REACHED = 1.01  # within 1% of the target loss


def seconds_to(clock: EpochClock, target: float) -> float | None:
    for i, loss in enumerate(clock.val_loss):
        if loss <= target * REACHED:
            return sum(clock.train_s[:i + 1])
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(table_models()))
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--paths", nargs="+", default=list(PATHS), choices=PATHS,
                    help="the first is the reference of the ratios")
    ap.add_argument("--tbptt-steps", type=int, default=44)
    ap.add_argument("--until-target", type=int, metavar="MAX_EPOCHS",
                    help="the other paths train up to MAX_EPOCHS epochs, stopping at the first "
                         "validation loss within 1%% of the reference's last, or once they have "
                         "trained as long as the reference: 's to loss' for a path slower per "
                         "epoch to learn but faster per update (default: --epochs for every path)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    tidy_library_logging()
    print(f"quick preset (quick32: its 32x32 twin), {a.epochs} epochs per path, "
          f"{a.threads} torch thread(s), {torch.backends.cpu.get_cpu_capability()}")
    for name in a.models:
        ref = a.paths[0]
        results = {ref: run(name, ref, a.epochs, a.tbptt_steps)}
        base_clock, steps, base_w = results[ref]
        target = base_clock.val_loss[-1]
        for p in a.paths[1:]:
            stop = StopAtTarget(target, sum(base_clock.train_s)) if a.until_target else None
            results[p] = run(name, p, a.until_target or a.epochs, a.tbptt_steps, stop)
        base_ups = steps / sum(base_clock.train_s)
        base_to = seconds_to(base_clock, target)
        print(f"\n{name}: {ref} makes {steps} updates; target validation joint loss "
              f"{target:.3e}, {ref}'s last ('final loss': a path's last one relative to it); "
              f"tbptt: windows of {a.tbptt_steps} steps")
        print(f"  {'path':16s} {'updates':>7s} {'updates/s':>9s} {'x ' + ref:>9s} "
              f"{'s to loss':>9s} {'x ' + ref:>9s} {'same weights':>12s} {'final loss':>10s}  "
              "validation joint loss per epoch")
        for path, (clock, n, w) in results.items():
            ups = n / sum(clock.train_s)
            to = seconds_to(clock, target)
            same = n == steps and all(torch.equal(w[k], base_w[k]) for k in base_w)
            speed = f"{base_to / to:9.2f}" if to and base_to else f"{'-':>9s}"
            rel = clock.val_loss[-1] / target - 1
            print(f"  {path:16s} {n:7d} {ups:9.3f} {ups / base_ups:9.2f} "
                  f"{(f'{to:.0f}' if to else '-'):>9s} {speed} {str(same):>12s} {rel:+10.1e}  "
                  + " ".join(f"{v:.3e}" for v in clock.val_loss))


if __name__ == "__main__":
    main()
