"""The blind reference: each motion's mean training command sequence, replayed open loop.

It sees no image and no joint; the evaluator tells it the motion (which a model must choose
from the image). Its success says how much of a motion the layout's variation leaves to
vision: where a trained model scores below it, the model's reach is worse than ignoring where
the bottle and the tool stand. Measured on the quick dataset (docs/notebook/recipe-search.md,
"Where the search
stands"): 15/16/14 of 30 on the Table I layouts, more than any model trained on raw frames.

    dava-eval --mean-plan data/quick.h5 --out eval/mean_plan
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from dava_sim.dataset import read_dataset
from dava_sim.env import ToolUseEnv

from dava_core.data.plans import mean_plans as plans_of

JOINT_DIM = 8
PLAN_FILE = "mean_plan.npz"  # the artifact name of a mean-plan cell's plans (``plans/``)


def mean_plans(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """``{motion: (T, 8) float32}``: the per-step mean of the training split's commands
    (``action``) per motion; a shorter episode counts as holding its last command."""
    return plans_of(read_dataset(path, splits=("train",)).splits.get("train", []))


class MeanPlanPolicy:
    """Replays ``plans[motion]`` step by step (the last command held past its end)."""

    needs_images = False  # the evaluator may skip rendering the model images
    joint_dim = JOINT_DIM

    def __init__(self, plans: Mapping[str, np.ndarray], source: str = "the plans") -> None:
        for motion, plan in plans.items():
            if plan.ndim != 2 or plan.shape[1] != JOINT_DIM:
                raise ValueError(f"plan for {motion} has shape {plan.shape}, expected (T, 8)")
        self.plans = dict(plans)
        self.source = source
        self._plan: np.ndarray | None = None
        self._t = 0

    @classmethod
    def from_dataset(cls, path: str | os.PathLike[str]) -> MeanPlanPolicy:
        return cls(mean_plans(path), source=f"dataset {path}")

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the plans to ``path`` (.npz, one (T, 8) array per motion); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **self.plans)  # type: ignore[arg-type]  # numpy stubs: **kwds as bool
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MeanPlanPolicy:
        """The plans :meth:`save` wrote (a mean-plan cell's ``plans/mean_plan.npz``)."""
        with np.load(path) as f:
            return cls({k: f[k].astype(np.float32) for k in f.files}, source=f"plans {path}")

    def bind(self, envs: Sequence[ToolUseEnv], motion: str) -> None:
        if motion not in self.plans:
            raise ValueError(f"{self.source} has no training episodes of {motion}; evaluate "
                             f"--motions {' '.join(sorted(self.plans))}")
        self._plan = self.plans[motion]

    def reset(self, batch_size: int) -> None:
        self._t = 0

    def step(self, image: np.ndarray,
             joint: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """image (unused), joint (B, 8) (unused but for the batch size) -> (B, 8) commands."""
        if self._plan is None:
            raise RuntimeError("MeanPlanPolicy.step before bind(): the evaluator binds it")
        cmd = self._plan[min(self._t, len(self._plan) - 1)]
        self._t += 1
        return np.repeat(cmd[None], joint.shape[0], axis=0), {}
