"""Experiment orchestration: typed configs, the Hydra app, MLflow tracking, reports, tuning.

``config`` (structured configs, validation), ``pipeline`` (config -> data, model, fit,
evaluation), ``train_app`` (``dava-train``), ``tracking`` (MLflow store, runs, cells),
``report`` (``dava-report``, Table I), ``tune`` (``dava-tune``, an Optuna package), and the
command lines over checkpoints and tracked runs: ``evaluate_cli`` (``dava-eval``),
``roles_report`` (``dava-roles``, Table II), ``pca_cli`` (``dava-pca``, Fig. 9),
``generalisation`` (``dava-generalise``).

May import everything in dava_core; nothing in dava_core imports it (the top room).
"""
