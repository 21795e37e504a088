"""Means over the valid steps of padded sequences (every loss term of every model uses them)."""

from __future__ import annotations

import torch
from torch import Tensor


def masked_mse(pred: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean of (pred - target)^2 over elements whose step is valid.

    pred/target ``(B, T, ...)``, mask bool ``(B, T)``. ``torch.where`` (not multiplication)
    keeps NaN/inf in padding from leaking into the loss or its gradient.
    """
    m = mask.reshape(*mask.shape, *([1] * (pred.dim() - 2)))
    sq = torch.where(m, (pred - target) ** 2, torch.zeros((), dtype=pred.dtype,
                                                          device=pred.device))
    per_step = pred[0, 0].numel()
    count = mask.sum().clamp(min=1) * per_step
    return sq.sum() / count


def next_step_mask(mask: Tensor) -> Tensor:
    """``(B, T)`` -> ``(B, T-1)``: pair (t, t+1) is valid when both steps are."""
    return mask[:, :-1] & mask[:, 1:]
