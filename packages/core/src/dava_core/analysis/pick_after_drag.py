"""The pick after the drag: does it fail through the *state* the drag leaves, or the *scene*?

The consecutive motion drags the bottle into the close range and then picks it, and every
trained model picks far worse there than on the picking layouts. Two explanations predict
different things. If the recurrent state carried through 60 steps of dragging is what fails,
the same model started afresh (a picking trial, reset state) in the scene the drag left
succeeds more often than the pick in the loop. If the scene is what fails (the bottle where a
drag leaves it, the tool lying beside it rather than in its rack, which the picking
demonstrations never show), the fresh pick fails as often, and the heads are further off the
bottle there than on ordinary picking layouts.

:func:`pick_after_drag` measures both on one policy:

1. consecutive trials in the loop (the evaluator's verdict and failure reasons), the scene
   captured at :data:`PICK_START` (the frame the demonstrations' pick begins: 60 drag frames
   plus one neutral frame);
2. every trial whose drag succeeded and whose tool lay released by then, restarted as a picking
   trial with the bottle and the tool where the drag left them (a fresh policy state);
3. the heads' distance from the bottle and the handle (median over the first
   :data:`HEAD_STEPS` steps, pixels of the model image) in those scenes and on ordinary picking
   layouts.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from dava_sim.env import ToolUseEnv
from dava_sim.expert import EPISODE_LENGTH
from dava_sim.layouts import (
    HANDLE_WORKSPACE,
    Layout,
    LayoutError,
    ToolPlacement,
    validate_layout,
)

from dava_core.evaluation.rollout import Policy, check_layouts, default_horizon, evaluate
from dava_core.evaluation.rollout_outcome import BOTH_FINGERS, OutcomeMonitor, tool_finger_contacts

PICK_START = EPISODE_LENGTH["dragging"] + 1  # the demonstrations' pick begins at this frame
HEAD_STEPS = 30  # the heads are compared over the pick's first steps (reach and descent)
HEAD_TARGETS = ("object", "tool_handle")  # head i against target i (the attention target)
WORKSPACE_MARGIN = 0.001  # [m] a tool pushed just outside the workspace is put back inside


@dataclass(frozen=True)
class DragTrial:
    """One consecutive trial in the loop. ``object_xy`` [m], ``tool_xy`` [m] (handle foot) and
    ``tool_yaw`` [rad] at :data:`PICK_START`; ``tool_held``: both fingers on the tool then;
    ``dragged``: the bottle rested in the close range by then; ``close_xy_cm`` and
    ``close_dz_cm``: the gripper tip's distance from the bottle's axis and its height above the
    bottle's centre [cm] when the pick first closed (None if it never did)."""

    index: int
    success: bool
    failure_reason: str | None
    dragged: bool
    tool_held: bool
    object_xy: tuple[float, float]
    tool_xy: tuple[float, float]
    tool_yaw: float
    close_xy_cm: float | None
    close_dz_cm: float | None


@dataclass
class PickAfterDrag:
    """The three measurements of :func:`pick_after_drag` (see the module docstring)."""

    trials: list[DragTrial]
    scene_indices: list[int]  # trials restarted as fresh picks, in the order of ``fresh``
    fresh: list[bool]  # success of the fresh pick in each of those scenes
    skipped: dict[int, str] = field(default_factory=dict)  # trial -> why it was not restarted
    head_error_px: dict[str, dict[str, float]] = field(default_factory=dict)
    picking_success: tuple[int, int] = (0, 0)  # on the ordinary picking layouts

    def in_loop(self) -> list[bool]:
        """The consecutive verdict of the trials that were restarted (the same scenes)."""
        by_index = {t.index: t.success for t in self.trials}
        return [by_index[i] for i in self.scene_indices]

    def summary(self) -> dict[str, float]:
        """Counts and medians, flat (for a CSV row or MLflow metrics)."""
        n = len(self.scene_indices)
        out: dict[str, float] = {
            "consecutive_success": sum(t.success for t in self.trials),
            "consecutive_trials": len(self.trials),
            "dragged_by_pick_start": sum(t.dragged for t in self.trials),
            "scenes": n,
            "in_loop_success": sum(self.in_loop()),
            "fresh_success": sum(self.fresh),
            "picking_success": self.picking_success[0],
            "picking_trials": self.picking_success[1],
        }
        for where, errs in self.head_error_px.items():
            for target, px in errs.items():
                out[f"head_px/{where}/{target}"] = px
        return out


def run_consecutive(policy: Policy, layouts: Sequence[Layout], horizon: int | None = None,
                    progress: bool = True) -> list[DragTrial]:
    """Consecutive trials closed loop, all in one batch (the evaluator's :func:`evaluate` and
    its verdict); the scene is read at :data:`PICK_START`."""
    layouts = check_layouts(layouts, "consecutive layouts")
    horizon = default_horizon("consecutive") if horizon is None else int(horizon)
    if horizon <= PICK_START:
        raise ValueError(f"horizon={horizon}: the pick after the drag starts at frame "
                         f"{PICK_START}; give a longer horizon")
    scene: dict[int, tuple] = {}

    def read_scene(t: int, idx: Sequence[int], envs: Sequence[ToolUseEnv],
                   monitors: Sequence[OutcomeMonitor]) -> None:
        if t != PICK_START:
            return
        for i, env, mon in zip(idx, envs, monitors, strict=True):
            pos, yaw = env.tool_pose(0)
            scene[i] = (mon.tracker.was_dragged, tool_finger_contacts(env) >= BOTH_FINGERS,
                        tuple(float(v) for v in env.privileged()["object"][:2]),
                        (float(pos[0]), float(pos[1])), float(yaw))

    res = evaluate(policy, layouts, "consecutive", horizon=horizon, batch_size=len(layouts),
                   progress=progress, on_step=read_scene)
    trials = []
    for r in res.records:
        was_dragged, held, obj, tool, yaw = scene[r.layout_index]
        c = r.pick_close
        trials.append(DragTrial(r.layout_index, r.success, r.failure_reason, bool(was_dragged),
                                bool(held), obj, tool, yaw,
                                None if c is None else float(c.object_xy_cm),
                                None if c is None else float(c.object_dz_cm)))
    return trials


def scene_layouts(trials: Sequence[DragTrial], tool: str = "squeegee"
                  ) -> tuple[list[Layout], list[int], dict[int, str]]:
    """Picking layouts of the scenes the drags left: the bottle and the (released) tool where
    they lay at :data:`PICK_START`. Trials whose drag had not succeeded, whose tool was still
    held, or whose scene is not a valid layout are skipped, with the reason."""
    out, idx, skipped = [], [], {}
    for t in trials:
        if not t.dragged:
            skipped[t.index] = "the bottle was not in the close range yet"
            continue
        if t.tool_held:
            skipped[t.index] = "the tool was still held"
            continue
        lay = Layout(t.object_xy[0], t.object_xy[1],
                     [ToolPlacement(tool, *_inside_workspace(t.tool_xy), t.tool_yaw)])
        try:
            validate_layout(lay)
        except LayoutError as exc:
            skipped[t.index] = str(exc)
            continue
        out.append(lay)
        idx.append(t.index)
    return out, idx, skipped


def _inside_workspace(xy: tuple[float, float]) -> tuple[float, float]:
    """A released tool can lie a few millimetres behind the workspace's near edge; move it just
    inside (the layout check would refuse it otherwise)."""
    lo_x, hi_x = HANDLE_WORKSPACE.x
    lo_y, hi_y = HANDLE_WORKSPACE.y
    x = min(max(xy[0], lo_x + WORKSPACE_MARGIN), hi_x - WORKSPACE_MARGIN)
    y = min(max(xy[1], lo_y + WORKSPACE_MARGIN), hi_y - WORKSPACE_MARGIN)
    return float(x), float(y)


def head_errors(policy: Policy, layouts: Sequence[Layout], motion: str = "picking",
                steps: int = HEAD_STEPS) -> tuple[dict[str, float], list[bool]]:
    """``motion`` trials at ``layouts``, run once: the median distance [px of the model image]
    of head i from :data:`HEAD_TARGETS` [i] over their first ``steps`` steps (empty for a
    policy without heads), and each trial's success."""
    if not layouts:
        return {}, []
    with tempfile.TemporaryDirectory(prefix="dava-pick-after-drag-") as tmp:
        res = evaluate(policy, layouts, motion, progress=False,
                       record_states=Path(tmp) / "states.npz")
        rec = dict(np.load(next(iter(res.states.values()))))
    success = [r.success for r in res.records]
    coords = rec.get("attention/coords")
    if coords is None:
        return {}, success
    h, w = tuple(getattr(policy, "image_size", (64, 64)))
    scale = np.array([w, h], np.float64)
    out = {}
    for head, target in enumerate(HEAD_TARGETS[: coords.shape[2]]):
        diff = (coords[:, :steps, head] - rec[f"scene/{target}_uv"][:, :steps]) * scale
        out[target] = float(np.nanmedian(np.linalg.norm(diff, axis=-1)))
    return out, success


def pick_after_drag(policy: Policy, consecutive: Sequence[Layout], picking: Sequence[Layout],
                    progress: bool = True) -> PickAfterDrag:
    """The in-loop consecutive trials, the fresh picks in their scenes, and the heads' errors
    there and on ``picking`` layouts (as many as there are scenes). The fresh picks' verdicts
    and their heads' errors come from one run of those scenes."""
    trials = run_consecutive(policy, consecutive, progress=progress)
    scenes, idx, skipped = scene_layouts(trials)
    errs_scene, fresh = head_errors(policy, scenes)
    errs_pick, picks = head_errors(policy, list(picking)[: max(len(scenes), 1)])
    errors = {k: v for k, v in (("scene", errs_scene), ("picking", errs_pick)) if v}
    return PickAfterDrag(trials, idx, fresh, skipped, errors, (sum(picks), len(picks)))
