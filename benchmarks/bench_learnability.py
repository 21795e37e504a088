"""The blob check (dava_core.training.learnability) for all six models, for the attention
settings the paper prints (temperature sqrt(HW), zero initial queries) and for the quick/cpu
recipe's settings of the four attention variants (composed as ``dava-train experiment=quick
model=<variant>`` would: query norm, tanh values, no attention loss terms). Prints figures;
asserts nothing.

Per model: position error (image units; predicting the mean ~0.2), distance of the closest
attention head to the blob, mean distance between heads (0 = identical heads), seconds.

With ``--task``: the task-frame check instead (``task_frame_check``: the bottle's image position
read from the simulator's first frames, 24 training layouts per motion, 10 held out), every
model at its quick-recipe settings on raw frames and on frames centred at the recipe's
``data.frame_gain``. Per model: held-out error, the mean guess's error, closest head, seconds.

Usage: .venv/bin/python benchmarks/bench_learnability.py [--steps 200] [--blob 4] [--threads 1]
       [--size 64] [--models active_layered,fcn_attention]   (128x128 frames: --size 128 --blob 8)
       .venv/bin/python benchmarks/bench_learnability.py --task [--models ...] [--size 32]
           [--experiment quick32] [--set 'model.strides=[2,1,1]']
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import torch
from dava_core.experiments.config import module_kwargs
from dava_core.experiments.tune.trial_config import compose
from dava_core.training.learnability import blob_check, task_frame_check

FAMILY = ("active_layered", "active_single", "passive_layered", "passive_single")
PAPER_PRINTED = {"attention_temperature": None, "query_init_std": 0.0}


def recipe(name: str, experiment: str = "quick", overrides: tuple[str, ...] = ()
           ) -> tuple[dict[str, Any], dict[str, Any], float]:
    """(model keys, loss keys, data.frame_gain) of a preset's recipe for a model: ``dava-train
    experiment=<experiment> model=<name> <overrides>`` composed by Hydra once, so the figures
    are those of what the table trains."""
    with tempfile.TemporaryDirectory() as out:
        cfg = compose([f"experiment={experiment}", f"model={name}", *overrides], Path(out))
    return (*module_kwargs(cfg.model), float(cfg.data.frame_gain))


def recipe_settings(name: str, experiment: str = "quick",
                    overrides: tuple[str, ...] = ()) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model, loss) keys of :func:`recipe`."""
    model, loss, _ = recipe(name, experiment, overrides)
    return model, loss


def task_table(steps: int, only: set[str], size: int = 64, experiment: str = "quick",
               overrides: tuple[str, ...] = ()) -> None:
    settings = " ".join((f"experiment={experiment}", *overrides))
    print(f"task-frame check: {steps} Adam steps (lr 3e-3), batch 8 x T 8, the bottle's image "
          f"position from the first {size}x{size} frame (model settings of: {settings})")
    print(f"{'model':<18} {'frames':<22} {'pos_err':>8} {'guess':>6} {'head_dist':>9} {'s':>6}")
    for name in MODELS:
        if only and name not in only:
            continue
        model, loss, gain = recipe(name, experiment, overrides)
        for label, g in (("raw", 0.0), (f"centred x {gain:g}", gain)):
            t0 = time.perf_counter()
            r = task_frame_check(name, steps=steps, frame_gain=g, model=model, loss=loss,
                                 size=size)
            hd = f"{r.head_dist:.3f}" if r.head_dist is not None else "-"
            print(f"{name:<18} {label:<22} {r.pos_err:8.3f} {r.mean_guess:6.3f} {hd:>9} "
                  f"{time.perf_counter() - t0:6.1f}", flush=True)


MODELS = (*FAMILY, "fcn_attention", "vanilla_fcn")


def blob_cases(only: set[str]) -> list[tuple[str, str, dict[str, Any] | None,
                                            dict[str, Any] | None]]:
    """(model, settings label, model keys, loss keys) of the blob check; the quick recipe's
    keys are composed only for the models asked for."""
    cases: list[tuple[str, str, dict[str, Any] | None, dict[str, Any] | None]] = [
        ("active_layered", "default", None, None),
        ("active_layered", "paper-printed tau, zero queries", PAPER_PRINTED, None),
        *[(n, "default", None, None) for n in FAMILY[1:]],
        *[(n, "quick recipe", *recipe_settings(n)) for n in FAMILY if not only or n in only],
        ("fcn_attention", "default", None, None),
        ("vanilla_fcn", "default", None, None),
    ]
    return [c for c in cases if not only or c[0] in only]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--blob", type=int, default=4, help="blob side in pixels")
    p.add_argument("--size", type=int, default=64, help="frame side in pixels")
    p.add_argument("--models", default="", help="comma-separated model names (default: all)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--task", action="store_true", help="the task-frame check instead")
    p.add_argument("--experiment", default="quick",
                   help="with --task: the preset whose model settings are checked")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="with --task: a Hydra override on top of the preset (repeatable), "
                        "e.g. --set 'model.strides=[2,1,1]'")
    a = p.parse_args()
    if (a.overrides or a.experiment != "quick") and not a.task:
        p.error("--experiment and --set apply to the task-frame check: add --task")
    only, known = {m for m in a.models.split(",") if m}, set(MODELS)
    if only - known:
        p.error(f"unknown model(s) {sorted(only - known)}; known: {', '.join(sorted(known))}")
    torch.set_num_threads(a.threads)
    if a.task:
        task_table(a.steps, only, a.size, a.experiment, tuple(a.overrides))
        return
    print(f"blob check: {a.steps} Adam steps (lr 3e-3), batch 8 x T 8, "
          f"{a.blob}x{a.blob}-pixel blob on {a.size}x{a.size} frames")
    print(f"{'model':<18} {'settings':<34} {'pos_err':>8} {'head_dist':>9} {'spread':>7} "
          f"{'s':>6}")
    for name, label, model, loss in blob_cases(only):
        t0 = time.perf_counter()
        r = blob_check(name, steps=a.steps, blob=a.blob, model=model, loss=loss, size=a.size)
        hd = f"{r.head_dist:.3f}" if r.head_dist is not None else "-"
        sp = f"{r.heads_spread:.3f}" if r.heads_spread is not None else "-"
        print(f"{name:<18} {label:<34} {r.pos_err:8.3f} {hd:>9} {sp:>7} "
              f"{time.perf_counter() - t0:6.1f}", flush=True)


if __name__ == "__main__":
    main()
