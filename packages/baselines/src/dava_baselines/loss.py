"""The baselines' losses: next-step joint + next-image MSE (+ next-keypoint MSE for FCN
Attention), all masked over valid steps (or (t, t+1) pairs) with dava_core's ``masked_mse``.

From a teacher-forced ``out`` (dicts of ``(B, T, ...)``, the predictions made at step t)::

    L_joint = MSE(joint^t,      target^t)           normalised command applied after frame t
    L_image = MSE(image_pred^t, i_image^{t+1})      [0, 1] pixels
    L_coord = MSE(coord_pred^t, coords^{t+1})       FCN Attention: keypoints the (shared)
                                                    spatial softmax finds on the next image
    L = alpha_joint L_joint + alpha_image L_image (+ alpha_coord L_coord)
        (+ alpha_target L_target: FCN Attention's keypoints pulled to the scene's parts,
         dava_core.models.loss.attention_target_loss; off by default)

As in eipl's SARNN, gradients flow through both sides of L_coord (``stop_target_grad`` detaches
the target side). Padded steps change neither the loss nor its gradients.
"""

from __future__ import annotations

from dataclasses import dataclass

from dava_core.models.chunking import joint_loss
from dava_core.models.loss import add_attention_target, check_attention_target
from dava_core.models.masked import masked_mse, next_step_mask
from dava_core.models.plain_config import PlainConfig, check_signs
from torch import Tensor


@dataclass(frozen=True)
class VanillaLossConfig(PlainConfig):
    """alpha_joint as the proposed model's (0.9); alpha_image eipl's image weight (0.1)."""

    alpha_joint: float = 0.9
    alpha_image: float = 0.1

    def __post_init__(self) -> None:
        check_signs(self, non_negative=("alpha_joint", "alpha_image"))


@dataclass(frozen=True)
class AttentionLossConfig(PlainConfig):
    """As :class:`VanillaLossConfig` plus eipl's point-loss weight ``alpha_coord`` (0.1; eipl
    ramps it in over 1000 epochs, here it is constant)."""

    alpha_joint: float = 0.9
    alpha_image: float = 0.1
    alpha_coord: float = 0.1
    stop_target_grad: bool = False
    alpha_target: float = 0.0  # the attention-target loss (dava_core.models.loss), on keypoints
    target_heads: tuple[str, ...] = ("object",)

    def __post_init__(self) -> None:
        check_signs(self, non_negative=("alpha_joint", "alpha_image", "alpha_coord"))
        check_attention_target(self)


def next_step_losses(out: dict[str, Tensor], batch: dict[str, Tensor],
                     cfg: VanillaLossConfig | AttentionLossConfig) -> dict[str, Tensor]:
    """``loss`` (weighted) and unweighted ``loss_joint`` (, ``loss_chunk``), ``loss_image``
    (, ``loss_coord``).

    out: ``joint (B,T,J)``, ``image_pred (B,T,3,H,W)`` (, ``coord_pred``/``coords (B,T,N,2)``);
    batch: dava_core.data.datamodule keys ``target`` (commands), ``image``, ``mask``.
    """
    pair = next_step_mask(batch["mask"])
    joint = joint_loss(out, batch["target"], batch["mask"])  # every offset of an action chunk
    l_image = masked_mse(out["image_pred"][:, :-1], batch["image"][:, 1:], pair)
    total = cfg.alpha_joint * joint.pop("train") + cfg.alpha_image * l_image
    losses = {**joint, "loss_image": l_image}
    if isinstance(cfg, AttentionLossConfig):
        target = out["coords"][:, 1:]
        if cfg.stop_target_grad:
            target = target.detach()
        l_coord = masked_mse(out["coord_pred"][:, :-1], target, pair)
        losses["loss_coord"] = l_coord
        total = total + cfg.alpha_coord * l_coord
        total = add_attention_target(losses, total, cfg, out["coords"], batch.get("target_uv"),
                                     batch["mask"])
    losses["loss"] = total
    return losses
