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
(:mod:`dava_core.analysis.attention_roles`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from dava_sim.dataset import Episode
from dava_sim.env import PRIVILEGED_KEYS, ToolUseEnv

from dava_core.evaluation.rollout_outcome import BOTH_FINGERS, tool_finger_contacts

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
        # one privileged read and one projection per env, all targets at once
        uv = np.stack([env.project(np.stack([p[k] for k in PRIVILEGED_KEYS]))
                       for env in envs for p in (env.privileged(),)])  # (B, K, 2)
        for i, key in enumerate(PRIVILEGED_KEYS):
            self.steps.setdefault(f"scene/{key}_uv", []).append(uv[:, i].astype(np.float32))
        seg = np.zeros(len(envs), np.int8)
        for j, env in enumerate(envs):
            holding = bool(env.layout.tools) and tool_finger_contacts(env) >= BOTH_FINGERS
            seg[j] = HOLDING if holding else (AFTER_RELEASE if self.held[j] else BEFORE_GRASP)
            self.held[j] |= holding
        self.steps.setdefault("scene/segment", []).append(seg)

    def arrays(self) -> dict[str, np.ndarray]:
        """``{key: (B, T, ...)}``."""
        return {k: np.stack(v, axis=1) for k, v in self.steps.items()}


def record_trials(rec: Mapping[str, np.ndarray], motion: str
                  ) -> tuple[list[np.ndarray], list[Episode], list[np.ndarray]]:
    """A saved record of ``motion`` trials -> per trial (head coordinates ``(T, N, 2)``, an
    :class:`Episode` carrying only the targets' projections, motion types ``(T,)``): the
    inputs of :func:`dava_core.analysis.attention_roles.assign_roles`."""
    seg = np.asarray(rec["scene/segment"])
    uv = {k[len("scene/"):]: np.asarray(rec[k]) for k in rec
          if k.startswith("scene/") and k.endswith("_uv")}
    coords, eps, types = [], [], []
    for i in range(seg.shape[0]):
        t = seg.shape[1]
        coords.append(np.asarray(rec["attention/coords"])[i])
        eps.append(Episode(motion=motion, image=np.zeros((t, 1, 1, 3), np.uint8),
                           joint=np.zeros((t, 1), np.float32),
                           action=np.zeros((t, 1), np.float32), phase=np.zeros(t, np.int8),
                           privileged={k: v[i] for k, v in uv.items()}, layout={}, seed=0,
                           name=f"{motion}_trial{i}"))
        types.append(motion_types(motion, seg[i]))
    return coords, eps, types


def motion_types(motion: str, segment: np.ndarray) -> np.ndarray:
    """``(T,)`` "picking"/"dragging" of a closed-loop trial of ``motion`` from its segments:
    a picking trial is picking throughout; a dragging or consecutive trial is dragging until
    the tool is released, picking (or back to neutral) after."""
    seg = np.asarray(segment)
    if motion == "picking":
        return np.full(seg.shape, "picking", dtype=object)
    return np.where(seg == AFTER_RELEASE, "picking", "dragging").astype(object)
