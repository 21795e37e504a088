"""Shared fixtures for the dava_sim tests (headless EGL rendering)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
