"""dava_sim: the MuJoCo tool-use task of Hiruma et al. (RA-L 2022), without torch.

Modules: ``scene`` (MJCF generation, tools), ``env`` (``ToolUseEnv``, 10 Hz, head camera),
``layouts`` (training/test layouts, files, validation), ``success`` (picked / dragged and the
per-motion judge), ``ik`` + ``expert`` (scripted demonstrator, ``run_episode``), ``camera``
(projection to normalised image coordinates); ``dataset``/``collect``/``viewer`` for data.
"""
