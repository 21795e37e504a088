"""Fitting a model: the Lightning trainer set-up and the seconds-long learnability checks.

``train``: :func:`fit_model` (trainer, callbacks, checkpoints); ``learnability``: the synthetic
find-a-blob check every recipe must pass before a long run; ``dagger``: ``dava-dagger``,
training episodes driven by a trained policy and labelled by the scripted expert.

May import: ``data``, ``models``, ``evaluation`` (the success-curve callback, the policy
that drives ``dagger``'s episodes) and ``analysis``
(the attention probe callback). Never ``experiments``.
"""
