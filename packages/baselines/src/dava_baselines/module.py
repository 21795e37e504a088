"""The two baselines as dava_core Lightning modules (same data, normaliser, policy, logging and
checkpointing as the proposed family): ``VanillaFCNModule`` and ``FCNAttentionModule``.

``model=`` and ``loss=`` are dicts of :class:`~dava_baselines.vanilla_fcn.VanillaFCNConfig` /
:class:`~dava_baselines.fcn_attention.FCNAttentionConfig` and the loss configs of
:mod:`dava_baselines.loss`; they are validated and completed with the defaults *before* the
base saves them, so a checkpoint's hparams hold the full configuration (a later change of a
default cannot silently change a reloaded model).

Logged: ``train|val/loss``, ``loss_joint``, ``loss_image`` (and ``loss_coord`` for FCN
Attention), unweighted except ``loss``.
"""

from __future__ import annotations

from typing import Any, ClassVar

from dava_core.models.lightning_module import SequenceLightningModule
from dava_core.models.loss import check_target_heads
from dava_core.models.plain_config import PlainConfig
from torch import Tensor, nn

from dava_baselines.fcn_attention import FCNAttention, FCNAttentionConfig
from dava_baselines.loss import AttentionLossConfig, VanillaLossConfig, next_step_losses
from dava_baselines.vanilla_fcn import DEFAULT_IMAGE_SIZE, VanillaFCN, VanillaFCNConfig


class _BaselineModule(SequenceLightningModule):
    """Completes ``model`` / ``loss`` dicts with the defaults; teacher-forced next-step loss."""

    model_config_cls: ClassVar[type[PlainConfig]]
    loss_config_cls: ClassVar[type[PlainConfig]]

    def __init__(self, model_name: str, joint_dim: int, model: dict[str, Any] | None = None,
                 loss: dict[str, Any] | None = None, **kwargs: Any) -> None:
        super().__init__(model_name, joint_dim,
                         model=self.model_config_cls.from_dict(model).to_dict(),
                         loss=self.loss_config_cls.from_dict(loss).to_dict(), **kwargs)

    def forward(self, images: Tensor, joints: Tensor) -> dict[str, Tensor]:
        """Teacher forcing: ``(B, T, 3, H, W)`` in [0, 1], ``(B, T, J)`` -> dict of (B, T, ...)."""
        return self.model(images, joints)

    def sequence_losses(self, batch: dict[str, Tensor], state: Any
                        ) -> tuple[dict[str, Tensor], Any]:
        out, last = self.model.forward_from(batch["image"], batch["joint_in"], state)
        return next_step_losses(out, batch, self.loss_config), last


class VanillaFCNModule(_BaselineModule):
    """Registered as ``vanilla_fcn``."""

    model_config_cls = VanillaFCNConfig
    loss_config_cls = VanillaLossConfig

    def build_model(self, cfg: dict[str, Any]) -> nn.Module:
        self.model_cfg = VanillaFCNConfig.from_dict(cfg)
        self.loss_config = VanillaLossConfig.from_dict(self.loss_cfg)
        size = self.hparams.get("image_size") or DEFAULT_IMAGE_SIZE
        return VanillaFCN(self.model_cfg, self.joint_dim, size, frame=self.frame_centering())


class FCNAttentionModule(_BaselineModule):
    """Registered as ``fcn_attention``."""

    model_config_cls = FCNAttentionConfig
    loss_config_cls = AttentionLossConfig

    def build_model(self, cfg: dict[str, Any]) -> nn.Module:
        self.model_cfg = FCNAttentionConfig.from_dict(cfg)
        self.loss_config = AttentionLossConfig.from_dict(self.loss_cfg)
        if self.loss_config.alpha_target > 0:
            check_target_heads(self.loss_config.target_heads, self.model_cfg.heads)
        return FCNAttention(self.model_cfg, self.joint_dim, frame=self.frame_centering())
