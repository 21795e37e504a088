"""Scripted expert: IK waypoints + minimum-jerk interpolation, planned stage by stage.

A motion is a sequence of *stages* (``tool``: grasp the tool handle; ``drag``: put the blade
beyond the object, pull, release the tool, back to neutral; ``pick``: grasp, lift, back to
neutral; ``hold``: stay). Each stage is planned when it begins, from the privileged state
at that moment (object position, tool pose, how the tool actually sits in the gripper), so
the pick of the consecutive motion is planned from where the drag really left the object.
Within a stage, segments interpolate either in joint space (free-space transfers) or in
Cartesian space with IK at every control step (descents, lifts, the pull: paths that must be
straight). IK runs on a private ``MjData`` (see :mod:`dava_sim.ik`); the expert only ever acts
through ``env.step`` with joint targets.

Episode lengths (frames, frame 0 = the reset observation at neutral): picking 60,
dragging 60, consecutive 120 (drag 60 + one neutral frame + pick 59).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .env import NEUTRAL_JOINT, ToolUseEnv
from .ik import IKSolver, top_down_rotation
from .layouts import CLOSE_RANGE, TOOL_RANGE
from .scene import (
    FINGER_LENGTH,
    GRIPPER_MAX_OPENING,
    HANDLE_HEIGHT,
    OBJECT_RADIUS,
    TIP_SITE_FROM_END,
)
from .success import SuccessTracker

PHASES: tuple[str, ...] = ("neutral", "reach", "grasp", "lift", "place", "drag", "release",
                           "return")
EPISODE_LENGTH: dict[str, int] = {"picking": 60, "dragging": 60, "consecutive": 120}
STAGES: dict[str, tuple[str, ...]] = {
    "picking": ("pick",),
    "dragging": ("tool", "drag"),
    "consecutive": ("tool", "drag", "hold", "pick"),
}

# --- grasp geometry [m] ------------------------------------------------------------------
# height of the gripper_tip site when grasping: fingertip ends 4.5 cm above the table (the
# palm then clears the bottle's trigger head by 1 cm)
PICK_TIP_Z = 0.045 + TIP_SITE_FROM_END
PICK_APPROACH = 0.09  # pre-grasp height above the grasp
PICK_LIFT = 0.12
# handle grasp: palm 1 cm above the handle top, fingers around the upper handle
HANDLE_TIP_Z = HANDLE_HEIGHT + 0.01 - FINGER_LENGTH + TIP_SITE_FROM_END
HANDLE_APPROACH = 0.06
TOOL_CARRY_LIFT = 0.015  # tool raised while it is carried
TOOL_PULL_LIFT = 0.003  # blade just above the table while pulling
BLADE_GAP = 0.012  # blade put this far beyond the object's far side
DRAG_GOAL_X = 0.5 * (CLOSE_RANGE.x[0] + CLOSE_RANGE.x[1])  # object centre after the pull
SIDE_SHIFT = 0.125  # tool moved sideways after the pull so its bar clears the object
CLOSED = 0.0


def min_jerk(s: np.ndarray | float) -> np.ndarray | float:
    """Minimum-jerk time scaling, 0 -> 1 with zero end velocity and acceleration."""
    return 10 * s**3 - 15 * s**4 + 6 * s**5


@dataclass
class _Pose:
    pos: np.ndarray  # gripper_tip target (3,) [m]
    yaw: float  # [rad]
    grip: float  # opening target [m]


class ScriptedExpert:
    """Stage-wise planned expert. ``next_target(step) -> (joint_target (8,), phase)``.

    ``step`` is the index of the frame just observed (``env.step_index``); the returned
    target is the one to apply to reach frame ``step + 1``. ``rng`` adds small waypoint and
    timing noise (same seed -> same demo); ``None`` gives the nominal demo.
    """

    def __init__(self, env: ToolUseEnv, motion: str,
                 rng: np.random.Generator | None = None) -> None:
        if motion not in STAGES:
            raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(STAGES)}")
        self.env = env
        self.motion = motion
        self.rng = rng
        self.length = EPISODE_LENGTH[motion]
        self.ik = IKSolver(env.model, rest=NEUTRAL_JOINT[:7].astype(float))
        self._targets: list[np.ndarray] = [NEUTRAL_JOINT.astype(float).copy()]
        self._phases: list[str] = ["neutral"]
        self._stages = list(STAGES[motion])
        self.ik_error = 0.0  # worst IK position error so far [m]

    # ---------------------------------------------------------------- public
    def next_target(self, step: int) -> tuple[np.ndarray, str]:
        """Joint target (8,) for frame ``step + 1`` and that frame's phase name."""
        while len(self._targets) <= step + 1 and self._stages:
            self._plan_stage(self._stages.pop(0))
        k = min(step + 1, len(self._targets) - 1)
        return self._targets[k].astype(np.float32), self._phases[k]

    @property
    def plan_done(self) -> bool:
        """Every stage planned (what is left is holding the last target)."""
        return not self._stages

    def replan(self, step: int, stages: tuple[str, ...]) -> None:
        """Queue ``stages`` to start at frame ``step + 1`` (the last target held until then):
        a reaction to a changed state once the plan is done (e.g. the object was moved back
        after the drag: ``("tool", "park", "drag")``)."""
        unknown = [st for st in stages if not hasattr(self, f"_plan_{st}")]
        if unknown:
            raise ValueError(f"unknown stage(s) {unknown}; stages: hold, pick, tool, park, "
                             "drag")
        while len(self._targets) <= step:
            self._append(self._phases[-1], self._targets[-1].copy())
        del self._targets[step + 1:], self._phases[step + 1:]
        self._stages.extend(stages)

    def phase_of(self, frame: int) -> str:
        """Phase label of a planned frame (frame 0 is 'neutral')."""
        return self._phases[min(frame, len(self._phases) - 1)]

    # ---------------------------------------------------------------- planning
    def _noise(self, scale: float, size: int | None = None) -> Any:
        if self.rng is None:
            return 0.0 if size is None else np.zeros(size)
        return self.rng.uniform(-scale, scale, size)

    def _jitter_steps(self) -> int:
        return 0 if self.rng is None else int(self.rng.integers(-1, 2))

    def _last_pose(self) -> _Pose:
        q = self._targets[-1]
        pos, rot = self.ik.forward(q[:7])
        # yaw of the hand's y axis (fingers close along it)
        return _Pose(pos, float(np.arctan2(-rot[0, 1], rot[1, 1])), float(q[7]))

    def _append(self, phase: str, q: np.ndarray) -> None:
        self._targets.append(q)
        self._phases.append(phase)

    def _joint_segment(self, phase: str, n: int, goal: _Pose | np.ndarray) -> None:
        q0 = self._targets[-1]
        if isinstance(goal, _Pose):
            q1 = np.empty(8)
            q1[:7] = self._solve(goal, q0[:7])
            q1[7] = goal.grip
        else:
            q1 = np.asarray(goal, dtype=float)
        for k in range(1, n + 1):
            self._append(phase, q0 + (q1 - q0) * min_jerk(k / n))

    def _cart_segment(self, phase: str, n: int, goal: _Pose) -> None:
        start = self._last_pose()
        q = self._targets[-1][:7]
        for k in range(1, n + 1):
            s = float(min_jerk(k / n))
            pose = _Pose(start.pos + (goal.pos - start.pos) * s,
                         start.yaw + (goal.yaw - start.yaw) * s,
                         start.grip + (goal.grip - start.grip) * s)
            q = self._solve(pose, q)
            self._append(phase, np.concatenate([q, [pose.grip]]))

    def _hold(self, phase: str, n: int, grip: float | None = None) -> None:
        q = self._targets[-1].copy()
        g0 = q[7]
        for k in range(1, n + 1):
            if grip is not None:
                q = q.copy()
                q[7] = g0 + (grip - g0) * min_jerk(k / n)
            self._append(phase, q)

    def _solve(self, pose: _Pose, seed: np.ndarray) -> np.ndarray:
        q, err = self.ik.solve(pose.pos, top_down_rotation(pose.yaw), seed)
        self.ik_error = max(self.ik_error, err)
        return q

    def _plan_stage(self, stage: str) -> None:
        getattr(self, f"_plan_{stage}")()

    def _plan_hold(self) -> None:
        self._hold("neutral", 1)

    def _plan_pick(self) -> None:
        """59 steps: reach above the object, descend, close, lift, back to neutral."""
        obj = self.env.privileged()["object"]
        xy = obj[:2] + self._noise(0.0015, 2)
        d = self._jitter_steps()
        above = _Pose(np.array([xy[0], xy[1], PICK_TIP_Z + PICK_APPROACH]), 0.0,
                      GRIPPER_MAX_OPENING)
        grasp = _Pose(np.array([xy[0], xy[1], PICK_TIP_Z]), 0.0, GRIPPER_MAX_OPENING)
        self._joint_segment("reach", 16 + d, above)
        self._cart_segment("reach", 9, grasp)
        self._hold("grasp", 6, grip=CLOSED)
        lift = _Pose(grasp.pos + [0.0, 0.0, PICK_LIFT], 0.0, CLOSED)
        self._cart_segment("lift", 9, lift)
        neutral = NEUTRAL_JOINT.astype(float).copy()
        neutral[7] = CLOSED
        self._joint_segment("return", 14, neutral)
        self._hold("neutral", 5 - d)

    def _plan_tool(self) -> None:
        """15 steps: reach above the tool handle, descend, close on it."""
        pos, yaw = self.env.tool_pose(0)
        # the fingers close along the hand's y axis = the tool's sideways axis
        xy = pos[:2] + self._noise(0.001, 2)
        above = _Pose(np.array([xy[0], xy[1], HANDLE_TIP_Z + HANDLE_APPROACH]), yaw,
                      GRIPPER_MAX_OPENING)
        grasp = _Pose(np.array([xy[0], xy[1], HANDLE_TIP_Z]), yaw, GRIPPER_MAX_OPENING)
        self._joint_segment("reach", 8, above)
        self._cart_segment("reach", 4, grasp)
        self._hold("grasp", 3, grip=CLOSED)

    def _plan_park(self) -> None:
        """8 steps, holding the tool: lift it and carry it sideways to the middle of the tool's
        start range (y), where the drag's path to behind the object is clear. Only a re-plan
        uses it (after a drag the tool lies beside the close range, where the blade's way out
        would sweep through an object put back at a distant place)."""
        start = self._last_pose()
        up = _Pose(start.pos + [0.0, 0.0, TOOL_CARRY_LIFT], start.yaw, CLOSED)
        self._cart_segment("place", 2, up)
        home_y = 0.5 * (TOOL_RANGE.y[0] + TOOL_RANGE.y[1])
        self._cart_segment("place", 6, _Pose(np.array([up.pos[0], home_y, up.pos[2]]),
                                             start.yaw, CLOSED))

    def _plan_drag(self) -> None:
        """44 steps: lift the tool, blade beyond the object, pull, release, return."""
        priv = self.env.privileged()
        obj = priv["object"]
        tip = priv["gripper_tip"]
        handle_pos, tool_yaw = self.env.tool_pose(0)
        # where the tool actually sits in the hand: blade offset from the tip, in the tool
        # frame (so the plan holds whatever small slip happened while closing)
        c, s = np.cos(tool_yaw), np.sin(tool_yaw)
        rot = np.array([[c, -s], [s, c]])
        blade_rel = rot.T @ (priv["tool_blade"][:2] - tip[:2])
        hand_yaw = self._last_pose().yaw
        yaw_off = hand_yaw - tool_yaw  # keep the same relative yaw, turn the tool to yaw 0
        goal_yaw = yaw_off

        def tip_for_blade(blade_xy: np.ndarray) -> np.ndarray:
            return blade_xy - blade_rel  # tool at yaw 0: tool frame == world frame

        z_carry = tip[2] + TOOL_CARRY_LIFT
        z_pull = tip[2] + TOOL_PULL_LIFT
        blade_half_thick = 0.006
        beyond_x = obj[0] + OBJECT_RADIUS + blade_half_thick + BLADE_GAP + self._noise(0.003)
        goal_x = DRAG_GOAL_X + OBJECT_RADIUS + blade_half_thick + self._noise(0.01)
        start = self._last_pose()
        blade_now = tip[:2] + rot @ blade_rel
        lift = _Pose(np.array([tip[0], tip[1], z_carry]), start.yaw, CLOSED)
        self._cart_segment("lift", 2, lift)
        # first along x (at the tool's side), then sideways behind the object: the blade never
        # sweeps through the object
        p1 = tip_for_blade(np.array([beyond_x, blade_now[1]]))
        self._cart_segment("place", 5, _Pose(np.array([p1[0], p1[1], z_carry]), goal_yaw, CLOSED))
        p2 = tip_for_blade(np.array([beyond_x, obj[1]]))
        self._cart_segment("place", 6, _Pose(np.array([p2[0], p2[1], z_carry]), goal_yaw, CLOSED))
        self._cart_segment("place", 2, _Pose(np.array([p2[0], p2[1], z_pull]), goal_yaw, CLOSED))
        p3 = tip_for_blade(np.array([goal_x, obj[1]]))
        self._cart_segment("drag", 11, _Pose(np.array([p3[0], p3[1], z_pull]), goal_yaw, CLOSED))
        # back off, then sideways so that the bar no longer runs over the object
        p4 = p3 + [0.02, 0.0]
        self._cart_segment("release", 2, _Pose(np.array([p4[0], p4[1], z_pull]), goal_yaw,
                                               CLOSED))
        p5 = p4 + [0.0, SIDE_SHIFT]
        self._cart_segment("release", 4, _Pose(np.array([p5[0], p5[1], z_pull]), goal_yaw,
                                               CLOSED))
        self._hold("release", 3, grip=GRIPPER_MAX_OPENING)
        up = _Pose(np.array([p5[0], p5[1], z_pull + 0.06]), goal_yaw, GRIPPER_MAX_OPENING)
        self._cart_segment("release", 2, up)
        self._joint_segment("return", 6, NEUTRAL_JOINT.astype(float))
        self._hold("neutral", 1)


# Phases in which the executed command must be the plan: contact-rich or precise (closing on
# the object or the handle, carrying, pulling). Action noise fades out before them.
PRECISE_PHASES = frozenset({"grasp", "lift", "place", "drag", "release"})
NOISE_LOOKAHEAD = 8  # frames: noise is off this long before a precise phase (servo settles)
NOISE_CORRELATION = 0.85  # per-step AR(1) factor of the action noise (about 0.7 s at 10 Hz)


class Perturbation(Protocol):
    """What drives the arm off the plan during a demonstration: ``(plan target (8,), frames
    until the next precise phase (:func:`frames_to_precise`), the observation of the frame just
    seen) -> executed command (8,)``. The label stays the plan; a perturbation must leave the
    command to the plan during precise phases (``to_precise == 0``)."""

    def __call__(self, target: np.ndarray, to_precise: int, obs: Any) -> np.ndarray: ...


class ActionNoise:
    """DART-style perturbation of the executed command (Laskey et al., CoRL 2017).

    The expert's plan stays the label; the arm is driven by ``plan + offset``, where the offset
    (7 arm joints, rad; the gripper is never perturbed) is a smooth AR(1) process of stationary
    std ``scale``. The recorded states then leave the plan, and the labels say how to come back
    to it: the examples a learned policy needs when its own errors push it off the path.
    It is off from :data:`NOISE_LOOKAHEAD` frames before a precise phase and during it.
    """

    def __init__(self, scale: float, rng: np.random.Generator) -> None:
        if scale < 0:
            raise ValueError(f"action noise scale={scale}: must be >= 0 rad")
        self.scale = float(scale)
        self.rng = rng
        self.offset = np.zeros(8)

    def __call__(self, target: np.ndarray, to_precise: int, obs: Any = None) -> np.ndarray:
        gate = 1.0 if to_precise > NOISE_LOOKAHEAD else 0.0
        a = NOISE_CORRELATION
        self.offset[:7] = a * self.offset[:7] + np.sqrt(1 - a * a) * self.scale * \
            self.rng.standard_normal(7)
        return (target + gate * self.offset).astype(np.float32)


NEVER = 10**6  # frames_to_precise when no precise phase is planned ahead


def frames_to_precise(expert: ScriptedExpert, frame: int) -> int:
    """Frames from ``frame`` to the first planned precise phase at or after it (0: ``frame``
    is precise, or is the episode's last, whose command must be the plan too); :data:`NEVER`
    when none is planned ahead."""
    if frame >= expert.length - 1:
        return 0
    for d, phase in enumerate(expert._phases[frame:]):
        if phase in PRECISE_PHASES:
            return d
    return NEVER


def run_episode(env: ToolUseEnv, motion: str, rng: np.random.Generator | None = None,
                layout: Any = None, noise: Perturbation | None = None) -> dict[str, Any]:
    """Reset ``env`` (optionally to ``layout``) and run the expert for ``motion``.

    ``noise``: perturb the executed command (:class:`ActionNoise`, or a learned policy's
    drive, ``dava_core.training.dagger``); ``action`` stays the plan.

    Returns per-frame arrays (T = 60/60/120): ``image`` (T,H,W,3) uint8, ``joint`` (T,8)
    float32 observed, ``action`` (T,8) float32 target applied after each frame (the last one
    repeats), ``phase`` (T,) int8 indices into PHASES, for each privileged key ``k``:
    ``k`` (T,3) float32 [m] and ``k + "_uv"`` (T,2) float32 normalised image coordinates;
    plus ``success`` (bool), ``motion`` and ``warnings``.
    """
    obs = env.reset(layout)
    expert = ScriptedExpert(env, motion, rng=rng)
    tracker = SuccessTracker(motion)
    T = expert.length
    h, w = env.image_size
    out: dict[str, Any] = {
        "image": np.zeros((T, h, w, 3), np.uint8),
        "joint": np.zeros((T, 8), np.float32),
        "action": np.zeros((T, 8), np.float32),
        "phase": np.zeros(T, np.int8),
    }
    keys = list(env.privileged())
    for k in keys:
        out[k] = np.zeros((T, 3), np.float32)
        out[k + "_uv"] = np.zeros((T, 2), np.float32)
    for t in range(T):
        out["image"][t] = obs.image
        out["joint"][t] = obs.joint
        out["phase"][t] = PHASES.index(expert.phase_of(t))
        priv = env.privileged()
        pts = np.stack([priv[k] for k in keys])
        uv = env.project(pts)
        for i, k in enumerate(keys):
            out[k][t] = priv[k]
            out[k + "_uv"][t] = uv[i]
        tracker.update(env)
        target, _ = expert.next_target(t)
        out["action"][t] = target
        if t < T - 1:
            executed = (target if noise is None
                        else noise(target, frames_to_precise(expert, t + 1), obs))
            obs = env.step(executed)
    out["success"] = tracker.success(env)
    out["motion"] = motion
    out["warnings"] = env.warnings()
    out["ik_error"] = expert.ik_error
    return out
