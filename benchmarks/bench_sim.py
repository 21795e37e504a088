"""Speed of the MuJoCo task: render per 64x64 frame, physics-only control step, and the
36 training episodes (12 per motion) run by the scripted expert with rendering.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_sim.py [--image-size 64] [--repeats 500]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from dava_sim.env import ToolUseEnv  # noqa: E402
from dava_sim.expert import run_episode  # noqa: E402
from dava_sim.layouts import MOTIONS, training_layouts  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=500)
    args = ap.parse_args()
    size = (args.image_size, args.image_size)
    env = ToolUseEnv(training_layouts("dragging")[0], image_size=size)

    env.render()  # warm-up: context and renderer creation
    t0 = time.perf_counter()
    for _ in range(args.repeats):
        env.render()
    render_ms = 1e3 * (time.perf_counter() - t0) / args.repeats
    print(f"render {size[0]}x{size[1]}: {render_ms:.3f} ms/frame (target < 1 ms)")

    env.render_enabled = False
    n = 100
    t0 = time.perf_counter()
    for _ in range(n):
        env.step(env.neutral_joint)
    step_ms = 1e3 * (time.perf_counter() - t0) / n
    print(f"physics-only control step (50 x 2 ms substeps): {step_ms:.3f} ms "
          f"({100.0 / step_ms:.0f}x real time)")

    env.render_enabled = True
    t0 = time.perf_counter()
    frames = ok = 0
    for motion in MOTIONS:
        for i, lay in enumerate(training_layouts(motion)):
            rec = run_episode(env, motion, rng=np.random.default_rng(i), layout=lay)
            frames += len(rec["joint"])
            ok += int(rec["success"])
    dt = time.perf_counter() - t0
    print(f"36 expert episodes with rendering: {dt:.2f} s ({frames} frames, "
          f"{1e3 * dt / frames:.2f} ms/frame), {ok}/36 successful")
    env.close()


if __name__ == "__main__":
    main()
