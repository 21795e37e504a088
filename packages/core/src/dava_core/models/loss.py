"""Masked losses: the bi-directional loss (paper eq. 6) and the optional neutral-state loss.

Bi-directional loss: the attention predictions made at step t are compared with step t+1,
the joint prediction with the command applied after frame t::

    L_feat  = MSE(feat_pred^t,  A_feat^{t+1})     A^{t+1}: the same (weight-shared) attention
    L_coord = MSE(coord_pred^t, A_coord^{t+1})        on the actual next image, exactly what the
    L_joint = MSE(joint_pred^t, target^t)             closed loop computes at t+1; target^t =
                                                      the dataset's ``action`` (the command the
                                                      robot executes, not the lagging observed
                                                      joints: docs/notebook/recipe-search.md)
    L = alpha_feat L_feat + alpha_coord L_coord + alpha_joint L_joint (+ neutral_weight L_neutral)

By default gradients flow through both sides of L_feat / L_coord (the lab's practice: the
attention is pulled towards what the predictor can anticipate); ``stop_target_grad`` detaches
the A^{t+1} side. Every mean runs over valid pairs only (``mask[t+1]``), so padding changes
neither the loss nor its gradients.

Attention-target loss (beyond the paper; off unless ``alpha_target`` > 0): head i's
coordinate pulled to where ``target_heads[i]`` is in the frame it sees, by the simulator's
projection (the batch's ``target_uv``)::

    L_target = MSE(A_coord^t[head i], uv^t[target_heads[i]])   over valid steps, heads i < K

The paper's heads find the bottle unsupervised; some fits never do (a seed whose heads settle on
static cells: ``attention/object_r2`` 0.0 whatever the precision). On a real robot the
positions would be annotated on the demonstrations' frames; here they are privileged.

Neutral-state loss (Section IV-B: "the internal states of all LSTMs were restricted to match
the initial/neutral state"): mean squared LSTM state (h and c) at neutral steps, the initial
state being zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from dava_core.data.datamodule import UV_TARGETS
from dava_core.models.chunking import joint_loss
from dava_core.models.masked import masked_mse, next_step_mask
from dava_core.models.plain_config import PlainConfig, check_signs

__all__ = ["LossConfig", "bidirectional_loss", "masked_mse", "next_step_mask"]


@dataclass(frozen=True)
class LossConfig(PlainConfig):
    config_label = "loss config"

    alpha_feat: float = 0.001
    alpha_coord: float = 0.0001
    alpha_joint: float = 0.9
    stop_target_grad: bool = False
    neutral_weight: float = 0.0  # off by default; the paper gives no weight
    alpha_target: float = 0.0  # attention-target loss (module doc); off in every preset
    target_heads: tuple[str, ...] = ("object",)  # head i -> this UV_TARGETS part

    def __post_init__(self) -> None:
        check_signs(self, non_negative=("alpha_feat", "alpha_coord", "alpha_joint",
                                        "neutral_weight"))
        check_attention_target(self)


def bidirectional_loss(out: dict[str, Tensor], joint_target: Tensor, mask: Tensor,
                       cfg: LossConfig, neutral: Tensor | None = None,
                       target_uv: Tensor | None = None) -> dict[str, Tensor]:
    """Loss terms from a teacher-forced ``out`` (see :mod:`dava_core.models.model`).

    joint_target ``(B, T, J)`` normalised commands (batch ``target``: step t's prediction is
    compared with step t's command); mask ``(B, T)``; neutral ``(B, T)``; target_uv
    ``(B, T, K, 2)`` the batch's part positions in [0, 1] (needed when ``alpha_target`` > 0).
    Returns ``loss`` (weighted total) and the unweighted ``loss_feat``, ``loss_coord``,
    ``loss_joint`` (, ``loss_chunk`` with an action chunk: :mod:`dava_core.models.chunking`),
    ``loss_neutral`` (, ``loss_target`` with the attention-target loss on).
    """
    pair = next_step_mask(mask)
    feat_t, coord_t = out["feat"][:, 1:], out["coords"][:, 1:]
    if cfg.stop_target_grad:
        feat_t, coord_t = feat_t.detach(), coord_t.detach()
    l_feat = masked_mse(out["feat_pred"][:, :-1], feat_t, pair)
    l_coord = masked_mse(out["coord_pred"][:, :-1], coord_t, pair)
    joint = joint_loss(out, joint_target, mask)  # with an action chunk: every offset
    total = cfg.alpha_feat * l_feat + cfg.alpha_coord * l_coord + cfg.alpha_joint * joint.pop(
        "train")
    losses = {"loss_feat": l_feat, "loss_coord": l_coord, **joint}
    total = add_attention_target(losses, total, cfg, out["coords"], target_uv, mask)
    if neutral is not None:
        state = out["state"]
        l_neutral = masked_mse(state, torch.zeros_like(state), neutral & mask)
        losses["loss_neutral"] = l_neutral
        if cfg.neutral_weight > 0:
            total = total + cfg.neutral_weight * l_neutral
    losses["loss"] = total
    return losses


def check_attention_target(cfg: Any) -> None:
    """``ValueError`` naming the key if a loss config's ``alpha_target`` / ``target_heads``
    (this module's :class:`LossConfig`, FCN Attention's) are not valid."""
    check_signs(cfg, non_negative=("alpha_target",))
    unknown = [t for t in cfg.target_heads if t not in UV_TARGETS]
    if unknown:
        raise ValueError(f"target_heads: unknown part(s) {unknown}; valid: "
                         f"{', '.join(UV_TARGETS)}")
    if cfg.alpha_target > 0 and not cfg.target_heads:
        raise ValueError("alpha_target > 0 needs at least one target_heads entry")


def check_target_heads(target_heads: tuple[str, ...], heads: int) -> None:
    """``ValueError`` when ``target_heads`` names more parts than a model has heads."""
    if len(target_heads) > heads:
        raise ValueError(f"target_heads {list(target_heads)} name more parts than the model's "
                         f"{heads} heads")


def add_attention_target(losses: dict[str, Tensor], total: Tensor, cfg: Any, coords: Tensor,
                         target_uv: Tensor | None, mask: Tensor) -> Tensor:
    """With ``cfg.alpha_target`` > 0 (``cfg``: any loss config with ``alpha_target`` and
    ``target_heads``): put :func:`attention_target_loss` in ``losses`` as ``loss_target`` and
    return ``total`` plus its weighted term; otherwise ``total`` as it is."""
    if cfg.alpha_target <= 0:
        return total
    l_target = attention_target_loss(coords, target_uv, mask, cfg.target_heads)
    losses["loss_target"] = l_target
    return total + cfg.alpha_target * l_target


def attention_target_loss(coords: Tensor, target_uv: Tensor | None, mask: Tensor,
                          target_heads: tuple[str, ...]) -> Tensor:
    """Mean squared image distance between head i's coordinate ``coords[:, :, i]`` (B, T, N, 2)
    and part ``target_heads[i]`` of ``target_uv`` (B, T, K, 2, :data:`UV_TARGETS` order), over
    valid steps and the supervised heads."""
    if target_uv is None:
        raise KeyError("loss.alpha_target > 0 needs the batch's 'target_uv' (the dataset's "
                       "privileged/<part>_uv projections); re-collect the dataset with "
                       "`dava-collect`")
    k = len(target_heads)
    check_target_heads(target_heads, coords.shape[2])
    index = torch.tensor([UV_TARGETS.index(t) for t in target_heads], device=target_uv.device)
    return masked_mse(coords[:, :, :k].float(), target_uv.index_select(2, index), mask)
