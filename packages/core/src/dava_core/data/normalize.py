"""Normalisation of joints and images, fitted on the training split and stored in checkpoints.

Joints are min-max scaled per joint into ``[lo, hi]`` (default ``(0.1, 0.9)``, the lab's eipl
practice: the margin keeps targets away from the edges an output activation may saturate at).
Images are uint8 ``(..., H, W, 3)`` in, float ``(..., 3, H, W)`` in ``[0, 1]`` out.

The statistics are plain float32 buffers (so they sit in ``state_dict`` and move with the
module's device) and round-trip through :meth:`Normalizer.to_dict` as plain lists, so a
checkpoint holding them loads with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

# A joint that never moves in the training split (span 0) would divide by zero; it is mapped
# to ``lo`` and un-mapped back to its constant value exactly.
_MIN_SPAN = 1e-6


class Normalizer(nn.Module):
    """Per-joint min-max scaling into ``joint_range`` and uint8 -> [0, 1] images."""

    joint_min: Tensor
    joint_max: Tensor

    def __init__(
        self,
        joint_min: Sequence[float] | np.ndarray | Tensor,
        joint_max: Sequence[float] | np.ndarray | Tensor,
        joint_range: Sequence[float] = (0.1, 0.9),
    ) -> None:
        super().__init__()
        jmin = torch.as_tensor(np.asarray(joint_min, dtype=np.float32))
        jmax = torch.as_tensor(np.asarray(joint_max, dtype=np.float32))
        if jmin.ndim != 1 or jmin.shape != jmax.shape:
            raise ValueError(f"joint_min/joint_max must be equal-length 1-D, got "
                             f"{tuple(jmin.shape)} and {tuple(jmax.shape)}")
        if torch.any(jmax < jmin):
            raise ValueError("joint_max must be >= joint_min for every joint")
        lo, hi = (float(v) for v in joint_range)
        if not hi > lo:
            raise ValueError(f"joint_range must be (lo, hi) with hi > lo, got {joint_range}")
        self.register_buffer("joint_min", jmin)
        self.register_buffer("joint_max", jmax)
        self.lo, self.hi = lo, hi

    # ------------------------------------------------------------------ construction / storage
    @classmethod
    def fit(cls, joints: np.ndarray, joint_range: Sequence[float] = (0.1, 0.9)) -> Normalizer:
        """Statistics from raw joints ``(N, J)`` (all training steps stacked)."""
        joints = np.asarray(joints, dtype=np.float32)
        return cls(joints.min(axis=0), joints.max(axis=0), joint_range)

    @classmethod
    def identity(cls, joint_dim: int) -> Normalizer:
        """Maps [0, 1] onto itself: a placeholder until real statistics are known."""
        return cls([0.0] * joint_dim, [1.0] * joint_dim, (0.0, 1.0))

    def to_dict(self) -> dict[str, list[float]]:
        """Plain-Python form (exact: float32 values survive a float64 round trip)."""
        return {
            "joint_min": [float(v) for v in self.joint_min.cpu()],
            "joint_max": [float(v) for v in self.joint_max.cpu()],
            "joint_range": [self.lo, self.hi],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normalizer:
        return cls(d["joint_min"], d["joint_max"], d.get("joint_range", (0.1, 0.9)))

    @property
    def joint_dim(self) -> int:
        return int(self.joint_min.shape[0])

    def _scale(self) -> Tensor:
        span = torch.clamp(self.joint_max - self.joint_min, min=_MIN_SPAN)
        return (self.hi - self.lo) / span

    # ------------------------------------------------------------------ joints
    def normalize_joint(self, joint: Tensor) -> Tensor:
        """Raw ``(..., J)`` -> ``[lo, hi]`` on the training range (may leave it outside)."""
        return (joint - self.joint_min) * self._scale() + self.lo

    def denormalize_joint(self, joint: Tensor) -> Tensor:
        """Inverse of :meth:`normalize_joint`."""
        return (joint - self.lo) / self._scale() + self.joint_min

    def normalize_joint_np(self, joint: np.ndarray) -> np.ndarray:
        """NumPy float64 version (used by policies, so raw -> norm -> raw is exact to ~1e-12)."""
        jmin, scale = self._np_stats()
        return (np.asarray(joint, dtype=np.float64) - jmin) * scale + self.lo

    def denormalize_joint_np(self, joint: np.ndarray) -> np.ndarray:
        jmin, scale = self._np_stats()
        return (np.asarray(joint, dtype=np.float64) - self.lo) / scale + jmin

    def model_inputs(self, image: np.ndarray, joint: np.ndarray) -> tuple[Tensor, Tensor]:
        """Raw arrays -> model inputs: uint8 image ``(..., H, W, 3)`` -> float32
        ``(..., 3, H, W)`` in [0, 1]; joints ``(..., J)`` -> normalised float32."""
        img = self.normalize_image(torch.from_numpy(np.ascontiguousarray(image)))
        return img, torch.from_numpy(self.normalize_joint_np(joint).astype(np.float32))

    def _np_stats(self) -> tuple[np.ndarray, np.ndarray]:
        jmin = self.joint_min.detach().cpu().numpy().astype(np.float64)
        jmax = self.joint_max.detach().cpu().numpy().astype(np.float64)
        return jmin, (self.hi - self.lo) / np.maximum(jmax - jmin, _MIN_SPAN)

    # ------------------------------------------------------------------ images
    @staticmethod
    def normalize_image(image: Tensor) -> Tensor:
        """uint8 ``(..., H, W, 3)`` -> float32 ``(..., 3, H, W)`` in [0, 1]."""
        return Normalizer.image_to_unit(image.movedim(-1, -3))

    @staticmethod
    def image_to_unit(image: Tensor) -> Tensor:
        """uint8 pixels -> float32 in [0, 1], layout unchanged: the one scaling of the frames,
        for the policies and for training's collate alike."""
        return image.to(torch.float32) / 255.0

    def extra_repr(self) -> str:
        return f"joint_dim={self.joint_dim}, joint_range=({self.lo}, {self.hi})"
