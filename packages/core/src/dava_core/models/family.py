"""The paper's model family as Lightning modules, registered as ``active_layered`` (proposed),
``active_single``, ``passive_layered`` and ``passive_single``: one class, four configs."""

from __future__ import annotations

from typing import Any

from torch import Tensor, nn

from dava_core.models.lightning_module import SequenceLightningModule
from dava_core.models.loss import LossConfig, bidirectional_loss, check_target_heads
from dava_core.models.model import VARIANTS, ModelConfig, VisuomotorAttentionModel
from dava_core.models.registry import register_model


class VisuomotorAttentionModule(SequenceLightningModule):
    """Attention model + bi-directional loss. ``model``: ModelConfig fields; ``loss``:
    LossConfig fields (both dicts, validated)."""

    model: VisuomotorAttentionModel

    def build_model(self, cfg: dict[str, Any]) -> nn.Module:
        self.model_cfg = ModelConfig.from_dict(cfg)
        self.loss_config = LossConfig.from_dict(self.loss_cfg)
        if self.loss_config.alpha_target > 0:
            check_target_heads(self.loss_config.target_heads, self.model_cfg.heads)
        return VisuomotorAttentionModel(self.model_cfg, self.joint_dim,
                                        frame=self.frame_centering())

    def forward(self, images: Tensor, joints: Tensor) -> dict[str, Tensor]:
        return self.model(images, joints)

    def sequence_losses(self, batch: dict[str, Tensor], state: Any
                        ) -> tuple[dict[str, Tensor], Any]:
        out, last = self.model.forward_from(batch["image"], batch["joint_in"], state)
        return bidirectional_loss(out, batch["target"], batch["mask"], self.loss_config,
                                  neutral=batch.get("neutral"),
                                  target_uv=batch.get("target_uv")), last


def _variant_builder(variant: str) -> Any:
    base = VARIANTS[variant]

    def build(**kwargs: Any) -> VisuomotorAttentionModule:
        model = dict(kwargs.pop("model", None) or {})
        for key in ("query", "predictor"):  # the name fixes these two
            if key in model and model[key] != getattr(base, key):
                raise ValueError(f"model {variant!r} has {key}={getattr(base, key)!r}, "
                                 f"config asks {model[key]!r}; choose the other variant name")
        full = ModelConfig.from_dict({**base.to_dict(), **model}).to_dict()
        return VisuomotorAttentionModule(model=full, **kwargs)

    build.model_config_cls = ModelConfig  # type: ignore[attr-defined]  (registry.config_classes)
    build.loss_config_cls = LossConfig  # type: ignore[attr-defined]
    # the name fixes these two (registry.model_defaults)
    build.model_defaults = {"query": base.query, "predictor": base.predictor}  # type: ignore[attr-defined]
    build.__name__ = f"build_{variant}"
    build.__qualname__ = build.__name__
    return build


BUILDERS = {name: _variant_builder(name) for name in VARIANTS}
# (column label, column of the paper's Table I)
_TABLE = {"active_layered": ("Active+Layered", 0), "active_single": ("Active+Single", 3),
          "passive_layered": ("Passive+Layered", 4), "passive_single": ("Passive+Single", 5)}
for _name, _builder in BUILDERS.items():
    _label, _column = _TABLE[_name]
    register_model(_name, _builder, label=_label, table_position=_column)
