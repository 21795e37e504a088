"""Closed-loop evaluation in MuJoCo: policies, rollouts, verdicts, videos, ``dava-eval``.

``policy`` wraps a checkpoint as a step-wise policy; ``rollout`` runs batched trials and the
evaluation protocol, ``results`` holds what they return; ``rollout_outcome`` judges a trial and
names its failure; ``rollout_video`` draws the attention on the frames; ``attention_record``
keeps per-step head coordinates next to the targets' projections; ``success_curve`` is the
training-time closed-loop callback; ``label_oracle`` replays a dataset's labels;
``expert_policy`` the scripted expert as a policy (``dava-eval`` is
:mod:`dava_core.experiments.evaluate_cli`).

May import: ``data``, ``models``, :mod:`dava_sim`. Never ``training`` or ``experiments``.
"""
