"""The blob check (dava_core.training.learnability) for all six models, and for the attention
settings the paper prints (temperature sqrt(HW), zero initial queries). Prints figures; asserts
nothing.

Per model: position error (image units; predicting the mean ~0.2), distance of the closest
attention head to the blob, mean distance between heads (0 = identical heads), seconds.

Usage: .venv/bin/python benchmarks/bench_learnability.py [--steps 200] [--blob 4] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import torch
from dava_core.training.learnability import blob_check

CASES = [
    ("active_layered", None),
    ("active_layered", {"attention_temperature": None, "query_init_std": 0.0}),
    ("active_single", None),
    ("passive_layered", None),
    ("passive_single", None),
    ("fcn_attention", None),
    ("vanilla_fcn", None),
]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--blob", type=int, default=4, help="blob side in pixels (64x64 frames)")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    print(f"blob check: {a.steps} Adam steps (lr 3e-3), batch 8 x T 8, "
          f"{a.blob}x{a.blob}-pixel blob")
    print(f"{'model':<18} {'settings':<34} {'pos_err':>8} {'head_dist':>9} {'spread':>7} "
          f"{'s':>6}")
    for name, overrides in CASES:
        t0 = time.perf_counter()
        r = blob_check(name, steps=a.steps, blob=a.blob, model=overrides)
        label = "paper-printed tau, zero queries" if overrides else "default"
        hd = f"{r.head_dist:.3f}" if r.head_dist is not None else "-"
        sp = f"{r.heads_spread:.3f}" if r.heads_spread is not None else "-"
        print(f"{name:<18} {label:<34} {r.pos_err:8.3f} {hd:>9} {sp:>7} "
              f"{time.perf_counter() - t0:6.1f}", flush=True)


if __name__ == "__main__":
    main()
