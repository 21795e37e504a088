"""Closed-loop rollout speed: control-step time per trial (render + policy + physics) for
Active+Layered (untrained weights: the timing does not depend on them) at batch 1 and batch 30,
p50 / p99, and the wall time of one full 90-trial evaluation (30 picking + 30 dragging + 30
consecutive at the default horizons 72 / 72 / 144).

    .venv/bin/python benchmarks/bench_rollout.py                 # 2 torch threads
    .venv/bin/python benchmarks/bench_rollout.py --threads 1 --skip-full

Per-trial step time at batch B = (time of the batch's control step) / B. Target (issue 5):
p99 < 10 ms at batch 1, i.e. real time at 10 Hz with ten times headroom. The machine's load
average is printed with the figures: the 2 cores are shared, so a busy machine inflates them.
``--ensemble K`` adds the same rows for an ensemble of K members (dava-ensembles' policy: K
forward passes per control step), ``--image-size 32`` the quick32 presets' images.

    .venv/bin/python benchmarks/bench_rollout.py --threads 1 --skip-full --image-size 32 \
        --ensemble 3
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from dava_core.evaluation.ensemble import EnsemblePolicy  # noqa: E402
from dava_core.evaluation.expert_policy import ExpertPolicy  # noqa: E402
from dava_core.evaluation.policy import ModelPolicy
from dava_core.evaluation.results import EvalResult  # noqa: E402
from dava_core.evaluation.rollout import evaluate, protocol_layouts, run_protocol  # noqa: E402
from dava_core.models.registry import build_module  # noqa: E402

PARTS = ("render", "policy", "physics")


def per_trial_ms(res: EvalResult) -> dict[str, np.ndarray]:
    """Per control step and trial [ms]: each part and their sum (videos excluded)."""
    b = res.timing["batch"]
    out = {k: 1e3 * res.timing[k] / b for k in PARTS}
    out["total"] = sum(out[k] for k in PARTS)
    return out


def report(label: str, res: EvalResult, skip: int) -> None:
    ms = {k: v[skip:] for k, v in per_trial_ms(res).items()}  # drop warm-up steps
    parts = "  ".join(f"{k} {np.percentile(ms[k], 50):.2f}" for k in PARTS)
    print(f"{label:15s} per trial-step: p50 {np.percentile(ms['total'], 50):6.2f} ms  "
          f"p99 {np.percentile(ms['total'], 99):6.2f} ms   (p50 parts: {parts})")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=2, help="torch intra-op threads (2)")
    p.add_argument("--steps", type=int, default=100, help="control steps timed per batch size")
    p.add_argument("--skip-full", action="store_true", help="skip the 90-trial evaluations")
    p.add_argument("--image-size", type=int, default=64, help="model input H = W (64)")
    p.add_argument("--ensemble", type=int, default=0, metavar="K",
                   help="also time an ensemble of K members (0: none)")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    print(f"torch threads {torch.get_num_threads()}, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    def model() -> ModelPolicy:
        size = [a.image_size, a.image_size]
        return ModelPolicy(build_module("active_layered", joint_dim=8, image_size=size), "cpu")

    policy = model()
    layouts = protocol_layouts(1000, 30, ["consecutive"])["consecutive"]
    policies = [("", policy)]
    if a.ensemble > 1:
        policies.append((f"ens{a.ensemble} ", EnsemblePolicy([policy, *(
            model() for _ in range(a.ensemble - 1))])))
    for label, pol in policies:
        for b in (1, 30):
            res = evaluate(pol, layouts[:b], "consecutive", horizon=a.steps, batch_size=b,
                           progress=False)
            report(f"{label}batch {b}", res, skip=3)
    if a.skip_full:
        return
    for name, pol in (("active_layered", policy), ("expert", ExpertPolicy())):
        t0 = time.perf_counter()
        res = run_protocol(pol, 1000, n_trials=30, batch_size=30, videos_per_motion=0,
                           progress=False)
        print(f"full 90-trial evaluation, {name:14s}: {time.perf_counter() - t0:6.1f} s wall "
              f"({res.summary()})")
    t0 = time.perf_counter()
    res = evaluate(policy, layouts[:2], "consecutive", video_dir="/tmp/dava_bench_videos",
                   videos_per_motion=2, progress=False)
    per_video = 1e3 * res.timing["video"].sum() / 2
    print(f"videos (256x256, 145 frames): render + overlay {per_video:.0f} ms per video")


if __name__ == "__main__":
    main()
