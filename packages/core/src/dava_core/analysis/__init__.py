"""What the trained models learned: attention probe, Table II roles, LSTM-state PCA.

``attention_targets``: per-head distances to the scene's parts and the probe callback, which
also logs ``motion_choice`` (the onset probe) and ``grasp_precision`` (the commanded gripper
position at the grasps), all three through ``teacher_forcing``'s one-episode pass;
``attention_roles``: assigning heads to targets per motion type (Table II); ``roles_report``
(``dava-roles``) and ``lstm_pca`` (``dava-pca``): the reports over an MLflow experiment.

May import: ``data``, ``models``, ``evaluation``, and ``experiments`` (tracking, report) in
its report entry points.
"""
