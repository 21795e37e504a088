"""dava_sim: the MuJoCo tool-use task of Hiruma et al. (RA-L 2022), without torch.

Modules: ``scene`` (MJCF generation, tools), ``env`` (``ToolUseEnv``, 10 Hz, head camera),
``layouts`` (training/test layouts, files, validation), ``success`` (picked / dragged and the
per-motion judge), ``ik`` + ``expert`` (scripted demonstrator, ``run_episode``), ``camera``
(projection to normalised image coordinates); ``dataset``/``collect``/``viewer`` for data.
"""

import os as _os

# Headless rendering unless the user chose a backend: every dava entry point that renders
# (dava-collect, dava-view, dava-eval, dava-train) imports this package before MuJoCo, and
# without a display MuJoCo's default (GLFW) dies with a traceback. DESIGN: MUJOCO_GL=egl.
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] == "egl":
    _os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
