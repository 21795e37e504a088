"""The label oracle: would a *perfect* model of the training labels succeed?

A model trained on a dataset can at best reproduce its labels. :func:`replay_labels` takes the
labels exactly as the data module serves them (normalised, then de-normalised with the
checkpoint's statistics, as a policy's output is), and replays them open loop as the joint
commands of the same closed-loop evaluator that scores the models, from each episode's own
layout. If this fails, no amount of training can succeed, so it is the first check to run
before any long training (``tests/core/test_label_oracle.py`` runs it on a collected dataset).

``source="target"`` replays what the models learn (the expert's commands, ``action``);
``source="joint"`` replays the observed joints shifted by one step (the labels the models
first learned), which fails: holding the bottle, the observed gripper opening is the
bottle's width while the command is 0, so commanding it squeezes nothing.

::

    result = replay_labels("data/tooluse.h5")           # EvalResult over all train episodes
    print(result.summary())                              # e.g. picking 12/12 ...
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Literal

import numpy as np
from dava_sim.layouts import Layout

from dava_core.data.datamodule import DemoDataModule
from dava_core.evaluation.results import EvalResult
from dava_core.evaluation.rollout import JOINT_DIM, default_horizon, evaluate


class ReplayPolicy:
    """Blind policy that plays back one command sequence per trial: trial ``b`` of the batch
    gets ``commands[b][k]`` at its ``k``-th step (raw units, (T, 8) each), then holds the last."""

    needs_images = False
    joint_dim = JOINT_DIM

    def __init__(self, commands: Sequence[np.ndarray]) -> None:
        self.commands = [np.asarray(c, dtype=np.float32) for c in commands]
        for i, c in enumerate(self.commands):
            if c.ndim != 2 or c.shape[1] != JOINT_DIM or len(c) == 0:
                raise ValueError(f"commands[{i}] must be (T, {JOINT_DIM}) with T >= 1, "
                                 f"got {c.shape}")
        self._k = 0

    def reset(self, batch_size: int) -> None:
        if batch_size != len(self.commands):
            raise ValueError(f"ReplayPolicy holds {len(self.commands)} sequences, the evaluator "
                             f"asks for a batch of {batch_size}: evaluate them in one batch")
        self._k = 0

    def step(self, image: np.ndarray, joint: np.ndarray
             ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        out = np.stack([c[min(self._k, len(c) - 1)] for c in self.commands])
        self._k += 1
        return out, {}


def replay_labels(data_path: str | os.PathLike[str], source: Literal["target", "joint"] =
                  "target", split: str = "train", progress: bool = False) -> EvalResult:
    """Replay every episode's labels of ``split`` from its layout; one :class:`EvalResult`
    over all motions (horizon: the evaluator's default for each motion)."""
    if source not in ("target", "joint"):
        raise ValueError(f"source must be 'target' or 'joint', got {source!r}")
    dm = DemoDataModule(data_path, shuffle=False)
    dm.setup()
    episodes = dm._require().splits.get(split, [])
    items = dm.train_set.items if split == "train" else dm.val_set.items  # type: ignore[union-attr]
    if not episodes:
        raise ValueError(f"dataset {data_path} has no {split!r} episodes to replay")
    norm = dm.normalizer
    by_motion: dict[str, tuple[list[Layout], list[np.ndarray]]] = {}
    for ep, item in zip(episodes, items, strict=True):
        labels = item["target"] if source == "target" else item["joint"]
        raw = norm.denormalize_joint_np(labels.numpy())
        if source == "joint":
            raw = np.concatenate([raw[1:], raw[-1:]])  # at step t: the joints seen at t+1
        layouts, cmds = by_motion.setdefault(ep.motion, ([], []))
        layouts.append(Layout.from_dict(ep.layout))
        cmds.append(raw)
    results = []
    for motion, (layouts, cmds) in by_motion.items():
        results.append(evaluate(ReplayPolicy(cmds), layouts, motion,
                                horizon=default_horizon(motion), batch_size=len(layouts),
                                progress=progress))
    return EvalResult.concat(results)
