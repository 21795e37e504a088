"""Success predicates on the simulator state, and the per-motion episode judge.

- ``picked``: the object body is >= 5 cm above its resting height AND touches both fingers
  (held by the gripper, not balanced on the tool or falling).
- ``dragged``: the object centre lies inside ``CLOSE_RANGE`` (x, y on the table) and the
  object is not lifted (it was dragged, not carried).
- episode: picking -> picked at the end; dragging -> dragged at the end; consecutive ->
  the object started outside the close range, was dragged into it at some frame, and is
  picked at the end.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .layouts import CLOSE_RANGE, MOTIONS
from .scene import OBJECT_REST_Z

if TYPE_CHECKING:
    from .env import ToolUseEnv

LIFT_THRESHOLD = 0.05  # [m] above the resting height


def lift_height(env: ToolUseEnv) -> float:
    """Object body height above its resting height [m]."""
    return float(env.privileged()["object"][2] - OBJECT_REST_Z)


def picked(env: ToolUseEnv) -> bool:
    """Object lifted >= 5 cm and in contact with both fingers."""
    return lift_height(env) >= LIFT_THRESHOLD and env.object_finger_contacts() == {"l", "r"}


def dragged(env: ToolUseEnv) -> bool:
    """Object centre inside the close range, resting on the table (< 1 cm lift)."""
    p = env.privileged()["object"]
    return CLOSE_RANGE.contains(float(p[0]), float(p[1])) and lift_height(env) < 0.01


class SuccessTracker:
    """Judges one episode of ``motion``; call ``update(env)`` every frame."""

    def __init__(self, motion: str) -> None:
        if motion not in MOTIONS:
            raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
        self.motion = motion
        self.was_dragged = False
        self.started_outside: bool | None = None

    def update(self, env: ToolUseEnv) -> None:
        now = dragged(env)
        if self.started_outside is None:
            self.started_outside = not now
        if now:
            self.was_dragged = True

    def success(self, env: ToolUseEnv) -> bool:
        """Verdict at the current (final) state."""
        self.update(env)
        if self.motion == "picking":
            return picked(env)
        if self.motion == "dragging":
            return dragged(env)
        return bool(self.started_outside) and self.was_dragged and picked(env)
