"""dava_baselines: the paper's two existing models (Section V-B), registered on import.

* ``vanilla_fcn``   - :class:`~dava_baselines.module.VanillaFCNModule` (Ito; Saito)
* ``fcn_attention`` - :class:`~dava_baselines.module.FCNAttentionModule` (DSAE; SARNN)

``dava_core.models.registry`` imports this package lazily, so ``build_module("vanilla_fcn", ...)``,
``fit_model`` and ``load_policy`` work without importing it by hand.
"""

from dava_core.models.registry import register_model

from dava_baselines.fcn_attention import FCNAttention, FCNAttentionConfig
from dava_baselines.loss import AttentionLossConfig, VanillaLossConfig
from dava_baselines.module import FCNAttentionModule, VanillaFCNModule
from dava_baselines.vanilla_fcn import VanillaFCN, VanillaFCNConfig

MODELS = {"vanilla_fcn": VanillaFCNModule, "fcn_attention": FCNAttentionModule}
register_model("vanilla_fcn", VanillaFCNModule, label="Vanilla FCN", has_attention=False,
               table_position=1)
register_model("fcn_attention", FCNAttentionModule, label="FCN Attention", table_position=2)

__all__ = ["MODELS", "AttentionLossConfig", "FCNAttention", "FCNAttentionConfig",
           "FCNAttentionModule", "VanillaFCN", "VanillaFCNConfig", "VanillaFCNModule",
           "VanillaLossConfig"]
