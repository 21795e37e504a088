"""Fitting a model: the Lightning trainer set-up and the seconds-long learnability checks.

``train``: :func:`fit_model` (trainer, callbacks, checkpoints); ``learnability``: the synthetic
find-a-blob check every recipe must pass before a long run.

May import: ``data``, ``models``, ``evaluation`` (the success-curve callback) and ``analysis``
(the attention probe callback). Never ``experiments``.
"""
