"""The pick tolerates a bottle a little off the planned grasp, and no more.

The expert plans its pick for the layout's bottle; a relocate event then moves the bottle by
(dx, dy) before the first control step, so the gripper closes where the bottle *was*. This is
the precision a policy must reach (docs/task.md): 1.5 cm off in either direction must still be
picked (the 6 cm finger pads; 2.4 cm pads dropped it along x), 4 cm off must not (the test
would pass for any pick that never closes on the bottle otherwise).
"""

import dataclasses

import pytest
from dava_sim.env import ToolUseEnv
from dava_sim.expert import run_episode
from dava_sim.layouts import RelocateEvent, training_layouts


def _picked_after_moving(dx: float, dy: float) -> bool:
    lay = training_layouts("picking")[0]
    moved = dataclasses.replace(
        lay, events=[RelocateEvent(step=0, x=lay.object_x + dx, y=lay.object_y + dy)])
    env = ToolUseEnv(moved, render=False)
    success = bool(run_episode(env, "picking", layout=moved)["success"])
    assert env.event_log == [{"step": 0, "applied": True}]
    return success


@pytest.mark.parametrize(("dx", "dy"), [(0.015, 0.0), (-0.015, 0.0), (0.0, 0.015),
                                        (0.0, -0.015)])
def test_pick_holds_a_bottle_1p5_cm_off(dx: float, dy: float) -> None:
    assert _picked_after_moving(dx, dy)


@pytest.mark.parametrize(("dx", "dy"), [(0.04, 0.0), (0.0, 0.04)])
def test_pick_misses_a_bottle_4_cm_off(dx: float, dy: float) -> None:
    assert not _picked_after_moving(dx, dy)
