"""Experiment orchestration: typed configs, the Hydra app, MLflow tracking, reports, tuning.

``config`` (structured configs, validation), ``pipeline`` (config -> data, model, fit,
evaluation), ``train_app`` (``dava-train``), ``tracking`` (MLflow store, runs, cells),
``report`` (``dava-report``, Table I), ``tune`` (``dava-tune``, an Optuna package).

May import everything in dava_core; nothing imports it except entry points and analysis
reports.
"""
