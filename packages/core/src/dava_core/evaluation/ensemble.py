"""Several trained policies run as one: the command at every step is their mean (or median).

Beyond the paper (which runs one model). Each member keeps its own recurrent state and sees the
same image and measured joints; the members' commands (B, J) in raw units are reduced joint by
joint. Why: the seeds of one recipe differ more than most levers do (picking 26/30, 0/30 and
14/30 at seeds 0-2 of the quick recipe, docs/models.md), and a closed-loop error that is one
seed's own (an arm joint 0.05 rad off, which moves the hand 3 cm) is what averaging removes; an
error the seeds share, it keeps. The median is robust to one member that runs elsewhere.

``info`` (attention coordinates, heatmaps, LSTM states) is the first member's: the rollout
records one model's attention, and the members' heads are not aligned with each other.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dava_core.evaluation.policy import ModelPolicy

REDUCTIONS = ("mean", "median")


class EnsemblePolicy:
    """``members`` (two or more :class:`ModelPolicy`) -> one policy; ``reduce``: mean | median."""

    def __init__(self, members: Sequence[ModelPolicy], reduce: str = "mean") -> None:
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        if reduce not in REDUCTIONS:
            raise ValueError(f"reduce={reduce!r}: valid: {', '.join(REDUCTIONS)}")
        dims = {m.joint_dim for m in members}
        sizes = {m.image_size for m in members}
        if len(dims) > 1 or len(sizes) > 1:
            raise ValueError("ensemble members must share their joints and image size; got "
                             f"joint dims {sorted(dims)} and image sizes {sorted(sizes)}")
        if any(m.joint_feedback < 1.0 for m in members):
            # the filter mixes in the member's own previous command, not the one sent
            raise ValueError("joint_feedback < 1 is not supported for an ensemble: each member "
                             "would filter with its own command, not the ensemble's; use 1")
        self.members = list(members)
        self.reduce = reduce
        self.joint_dim = members[0].joint_dim

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of the images every member was trained on."""
        return self.members[0].image_size

    def reset(self, batch_size: int) -> None:
        for m in self.members:
            m.reset(batch_size)

    def step(self, image: np.ndarray, joint: np.ndarray
             ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """image uint8 (B,H,W,3), joint (B,J) raw -> reduced command (B,J) raw, member 0's info."""
        outs = [m.step(image, joint) for m in self.members]
        commands = np.stack([c for c, _ in outs]).astype(np.float64)  # (M, B, J)
        reduced = commands.mean(0) if self.reduce == "mean" else np.median(commands, 0)
        return reduced.astype(np.float32), outs[0][1]
