"""Each motion's mean demonstration: the per-step mean of the training commands.

The blind reference replays it (:mod:`dava_core.evaluation.mean_plan`); the plan prior
(:mod:`dava_core.models.plan_prior`) predicts the command as a residual on a mixture of them.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from dava_sim.dataset import Episode


def mean_plans(episodes: Iterable[Episode]) -> dict[str, np.ndarray]:
    """``{motion: (T, J) float32}``: the per-step mean of ``episodes``' commands (``action``)
    per motion, T the motion's longest episode; a shorter episode counts as holding its last
    command. Each episode counts once."""
    by_motion: dict[str, list[np.ndarray]] = {}
    for ep in episodes:
        by_motion.setdefault(ep.motion, []).append(ep.action)
    plans = {}
    for motion, actions in by_motion.items():
        t = max(len(a) for a in actions)
        padded = [np.concatenate([a, np.repeat(a[-1:], t - len(a), 0)]) for a in actions]
        plans[motion] = np.mean(np.stack(padded), axis=0).astype(np.float32)
    return plans
