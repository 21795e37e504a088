"""Where a quick-recipe epoch's CPU time goes: the training epoch under torch.profiler, grouped
by kind of operator, and the per-epoch share of what runs beside it (validation, the success
curve, the probes, data loading). Prints figures; asserts nothing.

For each model: one training epoch of the quick preset (the table's own ``fit_from_config``,
no validation, curve or probes inside it) profiled with ``torch.profiler`` (self CPU time per
operator, grouped: convolutions, matrix products, elementwise activations, softmax, copies and
casts, the optimiser, the rest); then, timed alone on the trained module, one validation pass,
one success-curve point (``eval.curve_trials_per_motion`` trials per motion on the selection
layouts), one attention/onset/precision probe and one pass of the training dataloader. The
last table amortises them at the preset's periods (validation and probe every 10 epochs, the
curve every 50) into seconds per epoch.

Usage: .venv/bin/python benchmarks/bench_profile.py [--models active_layered vanilla_fcn ...]
       [--threads 1] [--preset quick|quick32]
       (the datasets first: `make collect` writes data/quick.h5 and quick32's data/quick32.h5,
       the same demonstrations at 32x32)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import lightning as L
import torch
from dava_core.experiments.app_logging import tidy_library_logging
from dava_core.experiments.pipeline import collection_seed, fit_from_config
from dava_core.experiments.tune.trial_config import compose
from torch.profiler import ProfilerActivity, profile

ONE_EPOCH = ["trainer.max_epochs=1", "trainer.val_every_n_epochs=2",
             "eval.curve_every_n_epochs=0", "eval.attention_probe_every_n_epochs=0"]
# operator name fragments -> group (first match wins)
# Ranges that torch.profiler records around Python code, not operators: their self time is the
# Python between the operators they contain. Lightning runs the whole training step (forward,
# loss, backward) inside the optimiser's step as a closure, so the "Optimizer.step#Adam.step"
# range's self time is the step's Python overhead, not Adam's arithmetic (Adam.step alone takes
# 3-6 ms an update for these models on one thread, 0.6-0.8 ms with fused=True).
RANGES = ("#", "[pl]", "[lightningmodule]", "[strategy]", "[callback]", "[trainingepochloop]",
          "[_trainingepochloop]", "[closure]", "profilerstep")
GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Python between operators (profiler ranges)", RANGES),
    ("convolutions", ("conv",)),
    ("optimiser (Adam's operators)", ("adam", "_foreach")),
    ("matrix products (LSTM, attention, MLP)", ("addmm", "mm", "bmm", "matmul", "linear",
                                                "lstm", "einsum")),
    ("softmax", ("softmax",)),
    ("elementwise activations", ("leaky_relu", "relu", "tanh", "sigmoid", "threshold")),
    ("copies and casts", ("copy", "to", "contiguous", "clone", "cat", "stack", "_to_copy")),
)


class EpochProfiler(L.Callback):
    """Profiles the training epoch itself (not set-up or the sanity check)."""

    def on_train_epoch_start(self, trainer, module) -> None:
        self.prof = profile(activities=[ProfilerActivity.CPU])
        self.prof.__enter__()
        self.start = time.perf_counter()

    def on_train_epoch_end(self, trainer, module) -> None:
        self.seconds = time.perf_counter() - self.start
        self.prof.__exit__(None, None, None)


def grouped(prof: profile) -> tuple[dict[str, float], dict[str, list[tuple[str, float]]]]:
    """Self CPU seconds per group of operators, and each group's largest entries."""
    out: dict[str, float] = defaultdict(float)
    members: dict[str, list[tuple[str, float]]] = defaultdict(list)
    for evt in prof.key_averages():
        name = evt.key.lower()
        group = next((g for g, keys in GROUPS if any(k in name for k in keys)), "the rest")
        out[group] += evt.self_cpu_time_total / 1e6
        members[group].append((evt.key, evt.self_cpu_time_total / 1e6))
    return dict(out), {g: sorted(v, key=lambda kv: -kv[1])[:6] for g, v in members.items()}


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def profile_model(name: str, preset_name: str = "quick") -> None:
    from dava_core.analysis.attention_targets import AttentionProbeCallback
    from dava_core.evaluation.success_curve import SuccessCurveCallback
    from dava_core.training.precision import resolve_precision

    with tempfile.TemporaryDirectory() as tmp:
        exp = f"experiment={preset_name}"
        preset = compose([exp, f"model={name}"], Path(tmp))  # the periods
        cfg = compose([exp, f"model={name}", *ONE_EPOCH], Path(tmp))
        if not Path(cfg.data.path).exists():
            sys.exit(f"bench_profile: no dataset at {cfg.data.path}; run `make collect` first "
                     "(it writes data/quick.h5 and data/quick32.h5)")
        prof = EpochProfiler()
        _, trainer = fit_from_config(cfg, Path(tmp), logger=False, callbacks=[prof])
        module, dm = trainer.lightning_module, trainer.datamodule
        groups, largest = grouped(prof.prof)
        total = sum(groups.values())
        print(f"\n{name}: training epoch {prof.seconds:.1f} s wall, {total:.1f} s self CPU "
              f"({resolve_precision(str(cfg.trainer.precision), str(cfg.trainer.accelerator))})")
        for g, sec in sorted(groups.items(), key=lambda kv: -kv[1]):
            print(f"  {g:42s} {sec:7.2f} s  {100 * sec / total:5.1f}%")
        for g in ("the rest", GROUPS[0][0]):
            print(f"  {g}, largest: " + ", ".join(f"{k} {v:.2f} s"
                                                   for k, v in largest.get(g, [])[:4]))
        e = preset.eval
        curve = SuccessCurveCallback(1, int(e.curve_trials_per_motion), list(e.motions),
                                     collection_seed=collection_seed(cfg),
                                     image_size=(int(cfg.data.image_height),
                                                 int(cfg.data.image_width)))
        probe = AttentionProbeCallback(str(cfg.data.path), 1)
        side = {
            "validation pass": (_timed(lambda: trainer.validate(module, datamodule=dm,
                                                                verbose=False)),
                                int(preset.trainer.val_every_n_epochs)),
            "success curve point": (_timed(lambda: curve.evaluate(module)),
                                    int(e.curve_every_n_epochs)),
            "probes (attention, onset, precision)": (
                _timed(lambda: probe.on_train_epoch_end(trainer, module)),
                int(e.attention_probe_every_n_epochs)),
            "dataloader alone (one epoch)": (
                _timed(lambda: [None for _ in dm.train_dataloader()]), 1),
        }
    print(f"  {'beside training':42s} {'s each':>7s} {'every':>6s} {'s/epoch':>8s}")
    amortised = prof.seconds
    for what, (sec, every) in side.items():
        per = sec / every if every else 0.0
        if not what.startswith("dataloader"):  # the epoch above already includes loading
            amortised += per
        print(f"  {what:42s} {sec:7.2f} {every:6d} {per:8.2f}")
    print(f"  {'one epoch with everything beside it':42s} {'':7s} {'':6s} {amortised:8.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["active_layered"])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--preset", choices=("quick", "quick32"), default="quick",
                    help="quick32: the same recipe on 32x32 frames (the attention family at "
                         "strides 2, 2, 1)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    tidy_library_logging()
    print(f"{a.preset} preset, {a.threads} torch thread(s)")
    for name in a.models:
        profile_model(name, a.preset)


if __name__ == "__main__":
    main()
