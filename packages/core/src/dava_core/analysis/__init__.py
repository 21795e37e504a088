"""What the trained models learned: attention probe, Table II roles, LSTM-state PCA.

``attention_targets``: per-head distances to the scene's parts and the probe callback, which
also logs ``motion_choice`` (the onset probe) and ``grasp_precision`` (the commanded gripper
position at the grasps), all three through ``teacher_forcing``'s one-episode pass;
``attention_roles``: assigning heads to targets per motion type (Table II); ``lstm_pca``: the
LSTM-state PCA (Fig. 9). Their reports over an MLflow experiment live in ``experiments``
(``dava-roles``, ``dava-pca``).

May import: ``data``, ``models``, ``evaluation``, ``training``; never ``experiments``.
"""
