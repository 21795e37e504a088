"""Does the model choose the motion from the image? The onset probe, in seconds.

Every motion starts at the neutral pose, and which one to run (pick the close bottle, or fetch
the tool for a distant one) can only be read from the image: over the first steps the picking
and dragging commands part by ~0.5 rad. Teacher-forced, the input joints reveal the motion
after a step or two, so a model can fit the data while ignoring where the bottle is; in closed
loop it then runs the same average start for every layout (measured: Active+Layered with
collapsed heads starts every picking trial towards the tool).

The probe runs each episode's first ``steps`` frames with the input joints held at the first
frame's (what the closed loop sees before the arm moves) and compares the predicted change of
the arm command over those steps with the demonstrated one::

    choice/onset_r2   1 - sum |pred - demo|^2 / sum |demo - mean demo|^2 over episodes
                      (arm joints, normalised units): 1 = the start follows the layout,
                      0 = the same start whatever the image (or worse: negative)

It needs no simulator and works for every model with the ``forward(images, joints)`` of the
family and the baselines.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from dava_sim.dataset import Episode

from dava_core.analysis.teacher_forcing import teacher_forced
from dava_core.data.normalize import Normalizer

CHOICE_PREFIX = "choice"
ONSET_METRIC = f"{CHOICE_PREFIX}/onset_r2"


@torch.no_grad()
def onset_displacements(module: torch.nn.Module, episodes: Sequence[Episode], steps: int = 6,
                        arm_joints: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and demonstrated ``command[steps-1] - command[0]`` per episode, both
    ``(E, arm_joints)`` in normalised units, with the input joints held at frame 0."""
    if steps < 2:
        raise ValueError(f"steps must be >= 2, got {steps}")
    norm: Normalizer = module.normalizer  # type: ignore[assignment]
    pred, demo = [], []
    for ep in episodes:
        k = min(steps, ep.length)
        out = teacher_forced(module, ep.image[:k], np.repeat(ep.joint[:1], k, axis=0))["joint"]
        out = out.float().cpu().numpy()
        act = norm.normalize_joint_np(ep.action[:k])
        pred.append(out[k - 1, :arm_joints] - out[0, :arm_joints])
        demo.append(act[k - 1, :arm_joints] - act[0, :arm_joints])
    return np.asarray(pred), np.asarray(demo)


def onset_r2(module: torch.nn.Module, episodes: Sequence[Episode], steps: int = 6) -> float:
    """``choice/onset_r2`` of ``module`` on ``episodes`` (see the module docstring)."""
    if len(episodes) < 2:
        raise ValueError(f"the onset probe needs at least 2 episodes, got {len(episodes)}")
    pred, demo = onset_displacements(module, episodes, steps)
    total = float(((demo - demo.mean(0)) ** 2).sum())
    if total <= 0:
        raise ValueError("every episode starts the same way: the onset probe needs episodes of "
                         "different motions")
    return 1.0 - float(((pred - demo) ** 2).sum()) / total
