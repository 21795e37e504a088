"""Top-down multi-head spatial attention (paper eq. 1-3).

Per head n, with K_n, V_n the head's channels of FCN1 / FCN2 over an h x w map (P = h*w)::

    M_n      = Softmax2D(K_n . Q_n / tau)            (h, w), sums to 1
    a_feat_n = sum_p M_n(p) V_feat_n(p)               (v_dim,)
    a_coord_n= sum_p M_n(p) V_coord(p)                (2,) in [0, 1]

V_coord is the absolute Cartesian position embedding: pixel centres ``((u+0.5)/w, (v+0.5)/h)``
with x = column and y = row, the convention of the dataset's privileged ``*_uv`` projections.
Being a convex combination of points in [0, 1]^2, every coordinate is in [0, 1].

The temperature ``tau``: the paper prints sqrt(P) (8 on the 8x8 map) but not the magnitudes of
K and Q it was tuned with. With Keras-like initialisation the logits K.Q/8 start at ~0.1, every
heatmap is near uniform and the heads never find a 4-pixel blob; with tau = 1 they do (the
learnability test, tests/core/test_learnability.py). ``temperature=None`` gives sqrt(P).

``normalize=True`` (cosine attention) divides K (per cell) and Q by their L2 norms first, so the
logits lie in [-1/tau, 1/tau]. Why: unbounded, K and Q grow under a high learning rate until
the softmax is one-hot (measured on trained Active+Layered models: key norms 40-430, logit
ranges 100-90000), the heatmap's gradient vanishes and the head stays on one cell for good.
With tau = 0.1 a head can still put ~0.99 of its mass on one cell of an 8x8 map, and the
cosine always keeps a gradient.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def position_grid(h: int, w: int, device: torch.device | None = None,
                  dtype: torch.dtype = torch.float32) -> Tensor:
    """``(h*w, 2)`` pixel-centre coordinates (x=col, y=row) in (0, 1), row-major."""
    ys = (torch.arange(h, device=device, dtype=dtype) + 0.5) / h
    xs = (torch.arange(w, device=device, dtype=dtype) + 0.5) / w
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], dim=-1)


class AttentionOutput(NamedTuple):
    feat: Tensor  # (..., N, v_dim)  a_feat per head
    coord: Tensor  # (..., N, 2)     a_coord per head, in [0, 1]
    heatmap: Tensor  # (..., N, P)   M per head (flattened h*w), sums to 1


class SpatialAttention(nn.Module):
    """Parameter-free eq. 1-3 over pre-split keys/values, so the FCNs can run once per batch.

    Use :meth:`split_key` / :meth:`split_value` on FCN outputs (any leading dims), then
    :meth:`forward` per step (or over all steps at once when the query is known).
    """

    def __init__(self, heads: int, q_dim: int, v_dim: int,
                 temperature: float | None = 1.0, normalize: bool = False) -> None:
        super().__init__()
        if temperature is not None and temperature <= 0:
            raise ValueError(f"attention temperature must be > 0 (or None: sqrt(P)), "
                             f"got {temperature}")
        self.heads, self.q_dim, self.v_dim = heads, q_dim, v_dim
        self.temperature = temperature
        self.normalize = normalize
        self._grid: dict[tuple, Tensor] = {}

    def grid(self, h: int, w: int, ref: Tensor) -> Tensor:
        key = (h, w, ref.device, ref.dtype)
        if key not in self._grid:  # cached: it is needed at every step
            self._grid[key] = position_grid(h, w, ref.device, ref.dtype)
        return self._grid[key]

    def split_key(self, k: Tensor) -> Tensor:
        """``(..., N*q_dim, h, w)`` -> ``(..., N, q_dim, P)``."""
        *lead, c, h, w = k.shape
        return k.reshape(*lead, self.heads, self.q_dim, h * w)

    def split_value(self, v: Tensor) -> Tensor:
        """``(..., N*v_dim, h, w)`` -> ``(..., N, P, v_dim)``."""
        *lead, c, h, w = v.shape
        return v.reshape(*lead, self.heads, self.v_dim, h * w).transpose(-1, -2)

    def forward(self, key: Tensor, value: Tensor, query: Tensor, hw: tuple[int, int]
                ) -> AttentionOutput:
        """key ``(..., N, q, P)``, value ``(..., N, P, v)``, query ``(..., N, q)``."""
        p = key.shape[-1]
        tau = math.sqrt(p) if self.temperature is None else self.temperature
        if self.normalize:  # cosine similarity: |logit| <= 1 / tau
            key, query = F.normalize(key, dim=-2), F.normalize(query, dim=-1)
        logits = (query.unsqueeze(-2) @ key).squeeze(-2) / tau  # (..., N, P)
        m = torch.softmax(logits, dim=-1)
        feat = (m.unsqueeze(-2) @ value).squeeze(-2)  # (..., N, v)
        coord = m @ self.grid(hw[0], hw[1], m)  # (..., N, 2)
        return AttentionOutput(feat, coord, m)
