"""dava_core: data module, attention model family, Lightning base, registry, policy.

Public entry points::

    from dava_core.data import DemoDataModule
    from dava_core.model import VARIANTS, ModelConfig, VisuomotorAttentionModel
    from dava_core.lightning_module import SequenceLightningModule
    from dava_core.registry import register_model, build_module, available_models
    from dava_core.policy import Policy, ModelPolicy, load_policy, CheckpointError
    from dava_core.train import fit_model
"""
