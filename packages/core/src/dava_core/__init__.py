"""dava_core: the reference implementation of deep active visual attention, by concern.

::

    data/         demonstrations -> batches (DemoDataModule, Normalizer)
    models/       attention family, baselines' registry, loss, Lightning module
    training/     fit_model, learnability checks, dava-dagger (policy-driven demonstrations)
    evaluation/   policies, closed-loop rollouts, verdicts, videos, dava-eval
    analysis/     attention probe, Table II roles, LSTM-state PCA
    experiments/  configs, dava-train (Hydra), MLflow tracking, reports, dava-tune
    conf/         the Hydra config tree (packaged data)

Dependencies point down this list's first four (data <- models <- evaluation <- training);
each subpackage's docstring names what it may import, and tests/core/test_import_rules.py
checks it. Entry points::

    from dava_core.data.datamodule import DemoDataModule
    from dava_core.models.model import VARIANTS, ModelConfig, VisuomotorAttentionModel
    from dava_core.models.lightning_module import SequenceLightningModule
    from dava_core.models.registry import register_model, build_module, available_models
    from dava_core.evaluation.policy import Policy, ModelPolicy, load_policy, CheckpointError
    from dava_core.training.train import fit_model
"""
