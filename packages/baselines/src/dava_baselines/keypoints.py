"""Spatial softmax (feature map -> keypoints, DSAE / eipl) and its inverse (keypoints -> Gaussian
heatmaps, Ichiwara's SARNN), on dava_core's coordinate convention.

Coordinates are pixel centres in [0, 1] with x = column and y = row
(:func:`dava_core.models.attention.position_grid`), the same as the proposed model's ``coords``, so
rollout videos overlay both the same way.

* :func:`spatial_softmax`: logits ``(..., N, h, w)`` -> maps ``M = softmax(logits / temperature)``
  over the ``h*w`` pixels (each sums to 1) and keypoints ``sum_p M(p) grid(p)`` ``(..., N, 2)``.
  eipl's temperature 1e-4 makes M almost one-hot (a differentiable arg-max).
* :func:`gaussian_heatmap`: keypoints ``(..., N, 2)`` -> ``exp(-|grid - k|^2 / width)``
  ``(..., N, h, w)`` in (0, 1], peak 1 at the keypoint; eipl's ``heatmap_size`` is ``width``
  (0.1 in normalised units, i.e. a Gaussian of std ~0.22 of the image side).
"""

from __future__ import annotations

import torch
from dava_core.models.attention import position_grid
from torch import Tensor


def spatial_softmax(logits: Tensor, temperature: float) -> tuple[Tensor, Tensor]:
    """``(..., N, h, w)`` -> ``(keypoints (..., N, 2) in [0, 1], maps (..., N, h, w))``."""
    *lead, n, h, w = logits.shape
    m = torch.softmax(logits.reshape(*lead, n, h * w) / temperature, dim=-1)
    grid = position_grid(h, w, logits.device, logits.dtype)  # (h*w, 2)
    return m @ grid, m.reshape(*lead, n, h, w)


def gaussian_heatmap(keypoints: Tensor, h: int, w: int, width: float) -> Tensor:
    """``(..., N, 2)`` keypoints in [0, 1] (x=col, y=row) -> ``(..., N, h, w)`` heatmaps."""
    grid = position_grid(h, w, keypoints.device, keypoints.dtype)  # (h*w, 2)
    d2 = (grid - keypoints.unsqueeze(-2)).square().sum(-1)  # (..., N, h*w)
    return torch.exp(-d2 / width).reshape(*keypoints.shape[:-1], h, w)
