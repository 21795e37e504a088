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
for _name, _cls in MODELS.items():
    register_model(_name, _cls)

__all__ = ["MODELS", "AttentionLossConfig", "FCNAttention", "FCNAttentionConfig",
           "FCNAttentionModule", "VanillaFCN", "VanillaFCNConfig", "VanillaFCNModule",
           "VanillaLossConfig"]
