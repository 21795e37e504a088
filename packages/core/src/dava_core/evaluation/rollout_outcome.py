"""Judging one closed-loop trial: the sim's success verdict plus a failure reason.

:class:`OutcomeMonitor` watches one :class:`dava_sim.env.ToolUseEnv` frame by frame. The
verdict is exactly the sim's own (:class:`dava_sim.success.SuccessTracker`, the predicates the
scripted expert is checked with); the monitor only adds diagnostics (was the object ever
grasped, lifted, was the tool grasped and released, did the object reach the close range) and
derives from them the first detectable reason of a failure:

==============================  ==============================================================
``tool_never_grasped``          dragging / consecutive: the fingers never closed on the tool
``object_not_reached_close``    the object's centre never entered the close range
``object_left_close``           it did, but is not there (resting) at the end
``tool_not_released``           consecutive: the drag succeeded, the tool is still in the hand
                                at the end and the object was never grasped
``never_grasped``               picking (or the pick of consecutive): no two-finger contact
``not_lifted``                  grasped, but never >= 5 cm up while held
``dropped``                     lifted while held at some frame, not held up at the end
``started_in_close``            consecutive: the object already started in the close range
``other``                       failed, none of the above explains it
==============================  ==============================================================

Where the gripper closed: a :class:`GripperClose` for the first step whose command closes the
gripper (``first_close``) and for the first one of the pick (``pick_close``: picking's first,
consecutive's first after the drag succeeded), with the gripper tip's horizontal distance from
the bottle's axis and from the tool handle at the frame the policy chose to close on. A
``never_grasped`` pick that closed 2 cm off the bottle missed by a little; one that closed 30
cm off, at the tool handle, ran the wrong motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dava_sim.env import ToolUseEnv
from dava_sim.scene import GRIPPER_MAX_OPENING
from dava_sim.success import SuccessTracker, dragged, picked

TOOL_NEVER_GRASPED = "tool_never_grasped"
OBJECT_NOT_REACHED_CLOSE = "object_not_reached_close"
OBJECT_LEFT_CLOSE = "object_left_close"
TOOL_NOT_RELEASED = "tool_not_released"
NEVER_GRASPED = "never_grasped"
NOT_LIFTED = "not_lifted"
DROPPED = "dropped"
STARTED_IN_CLOSE = "started_in_close"
OTHER = "other"
FAILURE_REASONS: tuple[str, ...] = (TOOL_NEVER_GRASPED, OBJECT_NOT_REACHED_CLOSE,
                                    OBJECT_LEFT_CLOSE, TOOL_NOT_RELEASED, NEVER_GRASPED,
                                    NOT_LIFTED, DROPPED, STARTED_IN_CLOSE, OTHER)
BOTH_FINGERS = frozenset({"l", "r"})
CLOSED_BELOW = GRIPPER_MAX_OPENING / 2  # a commanded finger separation under this closes [m]


@dataclass(frozen=True)
class GripperClose:
    """A control step whose command closed the gripper (the opening crossed below
    :data:`CLOSED_BELOW`), and where the gripper tip was on the frame that step acted on:
    horizontal distance [cm] to the bottle's axis and to the tool handle (NaN without a tool),
    and its height above the bottle's centre [cm]."""

    step: int
    object_xy_cm: float
    object_dz_cm: float
    tool_xy_cm: float


def _close_at(step: int, where: dict[str, np.ndarray]) -> GripperClose:
    tip, obj, handle = where["gripper_tip"], where["object"], where["tool_handle"]
    return GripperClose(step=step,
                        object_xy_cm=float(np.linalg.norm(tip[:2] - obj[:2]) * 100),
                        object_dz_cm=float((tip[2] - obj[2]) * 100),
                        tool_xy_cm=float(np.linalg.norm(tip[:2] - handle[:2]) * 100))


@dataclass
class Outcome:
    """Verdict and diagnostics of one finished trial.

    ``first_success_frame``: first frame at which the motion's success condition held
    (``None`` if never); ``object_pos`` (3,) [m] and ``object_quat`` (4,) (w, x, y, z) at the
    final frame; the ``*_ever`` flags accumulate over all frames (for consecutive, the object
    flags only after the drag succeeded).
    """

    success: bool
    failure_reason: str | None
    first_success_frame: int | None
    object_pos: np.ndarray
    object_quat: np.ndarray
    object_grasped_ever: bool
    object_picked_ever: bool
    tool_grasped_ever: bool
    tool_held_at_end: bool
    reached_close_ever: bool
    first_close: GripperClose | None = None
    pick_close: GripperClose | None = None


def tool_finger_contacts(env: ToolUseEnv, tool_index: int = 0) -> set[str]:
    """Which fingers ('l', 'r') touch any geom of tool ``tool_index`` (empty without tools)."""
    m, d = env.model, env.data
    if tool_index >= len(env.layout.tools):
        return set()
    tool = m.body(f"tool{tool_index}").id
    fingers = {m.body("finger_l").id: "l", m.body("finger_r").id: "r"}
    found: set[str] = set()
    for c in d.contact[: d.ncon]:
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        for a, b in ((b1, b2), (b2, b1)):
            if a == tool and b in fingers:
                found.add(fingers[b])
    return found


class OutcomeMonitor:
    """Call :meth:`update` on every frame the policy sees, :meth:`finish` on the last one."""

    def __init__(self, motion: str) -> None:
        self.motion = motion
        self.tracker = SuccessTracker(motion)  # validates the motion name
        self.frame = 0
        self.first_success_frame: int | None = None
        self.object_grasped_ever = False
        self.object_picked_ever = False
        self.tool_grasped_ever = False
        self.reached_close_ever = False
        self.first_close: GripperClose | None = None
        self.pick_close: GripperClose | None = None
        self._was_closed = False  # the command of the previous step had the gripper closed
        self._where: dict[str, np.ndarray] | None = None  # positions on the previous frame

    def _pick_stage(self) -> bool:
        return self.motion == "picking" or (self.motion == "consecutive"
                                            and self.tracker.was_dragged)

    def _watch_gripper(self, env: ToolUseEnv) -> None:
        """The command now applied was chosen on the previous frame: a close is placed there."""
        closed = bool(env.command[7] < CLOSED_BELOW)
        if closed and not self._was_closed and self._where is not None:
            close = _close_at(self.frame - 1, self._where)
            if self.first_close is None:
                self.first_close = close
            if self.pick_close is None and self._pick_stage():
                self.pick_close = close
        self._was_closed = closed
        self._where = env.privileged()

    def update(self, env: ToolUseEnv) -> None:
        """Observe the current frame (before the policy acts on it)."""
        self._watch_gripper(env)
        self.tracker.update(env)
        is_dragged = dragged(env)
        is_picked = picked(env)
        self.reached_close_ever |= is_dragged
        if self.motion != "picking" and tool_finger_contacts(env) >= BOTH_FINGERS:
            self.tool_grasped_ever = True
        if self._pick_stage():
            self.object_grasped_ever |= env.object_finger_contacts() >= BOTH_FINGERS
            self.object_picked_ever |= is_picked
        if self.first_success_frame is None and self._condition(is_dragged, is_picked):
            self.first_success_frame = self.frame
        self.frame += 1

    def _condition(self, is_dragged: bool, is_picked: bool) -> bool:
        if self.motion == "picking":
            return is_picked
        if self.motion == "dragging":
            return is_dragged
        return self._started_outside() and self.tracker.was_dragged and is_picked

    def _started_outside(self) -> bool:
        """The sim's consecutive verdict also needs the object to start outside the close
        range (``SuccessTracker.started_outside``; True where the tracker does not track it)."""
        return bool(getattr(self.tracker, "started_outside", True))

    def finish(self, env: ToolUseEnv) -> Outcome:
        """Observe the final frame and return the verdict (the sim's) with its diagnostics."""
        self.update(env)
        success = bool(self.tracker.success(env))
        tool_held = self.motion != "picking" and tool_finger_contacts(env) >= BOTH_FINGERS
        body = env.data.body("object")
        return Outcome(
            success=success,
            failure_reason=None if success else self._reason(env, tool_held),
            first_success_frame=self.first_success_frame,
            object_pos=np.array(body.xpos, dtype=float),
            object_quat=np.array(body.xquat, dtype=float),
            object_grasped_ever=self.object_grasped_ever,
            object_picked_ever=self.object_picked_ever,
            tool_grasped_ever=self.tool_grasped_ever,
            tool_held_at_end=bool(tool_held),
            reached_close_ever=self.reached_close_ever,
            first_close=self.first_close,
            pick_close=self.pick_close,
        )

    def _reason(self, env: ToolUseEnv, tool_held: bool) -> str:
        if self.motion in ("dragging", "consecutive") and not self.tracker.was_dragged:
            if not self.tool_grasped_ever:
                return TOOL_NEVER_GRASPED
            return OBJECT_NOT_REACHED_CLOSE
        if self.motion == "dragging":
            return OBJECT_LEFT_CLOSE if not dragged(env) else OTHER
        if self.motion == "consecutive" and not self._started_outside():
            return STARTED_IN_CLOSE
        if self.motion == "consecutive" and tool_held and not self.object_grasped_ever:
            return TOOL_NOT_RELEASED
        if not self.object_grasped_ever:
            return NEVER_GRASPED
        if self.object_picked_ever:
            return DROPPED
        return NOT_LIFTED
