"""Masked losses: the bi-directional loss (paper eq. 6) and the optional neutral-state loss.

Bi-directional loss: the attention predictions made at step t are compared with step t+1,
the joint prediction with the command applied after frame t::

    L_feat  = MSE(feat_pred^t,  A_feat^{t+1})     A^{t+1}: the same (weight-shared) attention
    L_coord = MSE(coord_pred^t, A_coord^{t+1})        on the actual next image, exactly what the
    L_joint = MSE(joint_pred^t, target^t)             closed loop computes at t+1; target^t =
                                                      the dataset's ``action`` (the command the
                                                      robot executes, not the lagging observed
                                                      joints: docs/models.md)
    L = alpha_feat L_feat + alpha_coord L_coord + alpha_joint L_joint (+ neutral_weight L_neutral)

By default gradients flow through both sides of L_feat / L_coord (the lab's practice: the
attention is pulled towards what the predictor can anticipate); ``stop_target_grad`` detaches
the A^{t+1} side. Every mean runs over valid pairs only (``mask[t+1]``), so padding changes
neither the loss nor its gradients.

Neutral-state loss (Section IV-B: "the internal states of all LSTMs were restricted to match
the initial/neutral state"): mean squared LSTM state (h and c) at neutral steps, the initial
state being zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from dava_core.models.plain_config import PlainConfig


@dataclass(frozen=True)
class LossConfig(PlainConfig):
    config_label = "loss config"

    alpha_feat: float = 0.001
    alpha_coord: float = 0.0001
    alpha_joint: float = 0.9
    stop_target_grad: bool = False
    neutral_weight: float = 0.0  # off by default; the paper gives no weight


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


def bidirectional_loss(out: dict[str, Tensor], joint_target: Tensor, mask: Tensor,
                       cfg: LossConfig, neutral: Tensor | None = None) -> dict[str, Tensor]:
    """Loss terms from a teacher-forced ``out`` (see :mod:`dava_core.models.model`).

    joint_target ``(B, T, J)`` normalised commands (batch ``target``: step t's prediction is
    compared with step t's command); mask ``(B, T)``; neutral ``(B, T)``.
    Returns ``loss`` (weighted total) and the unweighted ``loss_feat``, ``loss_coord``,
    ``loss_joint`` and ``loss_neutral``.
    """
    pair = next_step_mask(mask)
    feat_t, coord_t = out["feat"][:, 1:], out["coords"][:, 1:]
    if cfg.stop_target_grad:
        feat_t, coord_t = feat_t.detach(), coord_t.detach()
    l_feat = masked_mse(out["feat_pred"][:, :-1], feat_t, pair)
    l_coord = masked_mse(out["coord_pred"][:, :-1], coord_t, pair)
    l_joint = masked_mse(out["joint"], joint_target, mask)
    total = cfg.alpha_feat * l_feat + cfg.alpha_coord * l_coord + cfg.alpha_joint * l_joint
    losses = {"loss_feat": l_feat, "loss_coord": l_coord, "loss_joint": l_joint}
    if neutral is not None:
        state = out["state"]
        l_neutral = masked_mse(state, torch.zeros_like(state), neutral & mask)
        losses["loss_neutral"] = l_neutral
        if cfg.neutral_weight > 0:
            total = total + cfg.neutral_weight * l_neutral
    losses["loss"] = total
    return losses
