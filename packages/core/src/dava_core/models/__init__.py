"""The model family: attention, query sources, predictors, the loss, the Lightning module.

Parts (``attention``, ``encoder``, ``query``, ``predictor``, ``init``) compose into
:class:`model.VisuomotorAttentionModel`; ``family`` registers the four variants (an ablation is
a config); ``registry`` maps model names to builders (the baselines register there too);
``lightning_module`` is the training/validation step shared by every model; ``loss`` the
bi-directional loss.

May import: :mod:`dava_core.data` only. Never orchestration (``experiments``), evaluation or
training: a model must load and run without MLflow, Hydra or MuJoCo (test: tests/core/
test_import_rules.py).
"""
