"""The per-step attention record of a closed-loop trial: where each head looks, where the scene's
targets are, and which segment of the motion the step belongs to.

Saved by the evaluator next to the LSTM states (``dava-eval --record-states``,
``states_<motion>.npz``), as ``(trials, horizon, ...)`` arrays::

    attention/coords     (N, 2)  each head's coordinate, x = column, y = row, in [0, 1]
                                 (only for policies that return ``coords``)
    scene/<target>_uv    (2,)    the projection of gripper_tip, tool_blade, tool_handle, object
                                 (NaN for a tool that is absent)
    scene/segment        ()      0 before the tool is grasped, 1 while both fingers hold it,
                                 2 after it was released (from the simulator's contacts)

:func:`motion_types` turns a trial's segments into Table II's "picking" / "dragging"
(:mod:`dava_core.attention_roles`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from dava_sim.env import PRIVILEGED_KEYS, ToolUseEnv

from dava_core.rollout_outcome import BOTH_FINGERS, tool_finger_contacts

BEFORE_GRASP, HOLDING, AFTER_RELEASE = 0, 1, 2


class AttentionRecorder:
    """Collects one batch of trials' record, step by step (see the module docstring)."""

    def __init__(self, n_envs: int) -> None:
        self.held = [False] * n_envs  # the tool was held at some earlier step
        self.steps: dict[str, list[np.ndarray]] = {}

    def add(self, envs: Sequence[ToolUseEnv], info: Mapping[str, Any] | None) -> None:
        """Record the step the policy just acted on (``info``: its output)."""
        coords = info.get("coords") if isinstance(info, Mapping) else None
        if coords is not None:
            self.steps.setdefault("attention/coords", []).append(np.asarray(coords).copy())
        for key in PRIVILEGED_KEYS:
            uv = np.stack([env.project(env.privileged()[key][None])[0] for env in envs])
            self.steps.setdefault(f"scene/{key}_uv", []).append(uv.astype(np.float32))
        seg = np.zeros(len(envs), np.int8)
        for j, env in enumerate(envs):
            holding = bool(env.layout.tools) and tool_finger_contacts(env) >= BOTH_FINGERS
            seg[j] = HOLDING if holding else (AFTER_RELEASE if self.held[j] else BEFORE_GRASP)
            self.held[j] |= holding
        self.steps.setdefault("scene/segment", []).append(seg)

    def arrays(self) -> dict[str, np.ndarray]:
        """``{key: (B, T, ...)}``."""
        return {k: np.stack(v, axis=1) for k, v in self.steps.items()}


def motion_types(motion: str, segment: np.ndarray) -> np.ndarray:
    """``(T,)`` "picking"/"dragging" of a closed-loop trial of ``motion`` from its segments:
    a picking trial is picking throughout; a dragging or consecutive trial is dragging until
    the tool is released, picking (or back to neutral) after."""
    seg = np.asarray(segment)
    if motion == "picking":
        return np.full(seg.shape, "picking", dtype=object)
    return np.where(seg == AFTER_RELEASE, "picking", "dragging").astype(object)
