"""Success predicates accept a real pick/drag and reject dropped or unmoved objects."""

import numpy as np
import pytest
from dava_sim.env import ToolUseEnv
from dava_sim.expert import EPISODE_LENGTH, ScriptedExpert
from dava_sim.layouts import MOTIONS, training_layouts
from dava_sim.success import SuccessTracker, dragged, lift_height, picked


def _env(motion: str) -> ToolUseEnv:
    return ToolUseEnv(training_layouts(motion)[0], render=False)


@pytest.mark.parametrize("motion", MOTIONS)
def test_unmoved_object_is_rejected(motion: str) -> None:
    env = _env(motion)
    tracker = SuccessTracker(motion)
    for _ in range(EPISODE_LENGTH[motion]):
        tracker.update(env)
        env.step(env.neutral_joint)
    assert not picked(env)
    if motion == "picking":
        assert dragged(env)  # a close object sits in the close range already ...
    else:
        assert not dragged(env)
    assert not tracker.success(env)  # ... but none of the motions succeeds


def _run_expert(env: ToolUseEnv, motion: str, steps: int) -> SuccessTracker:
    expert = ScriptedExpert(env, motion)
    tracker = SuccessTracker(motion)
    for t in range(steps):
        tracker.update(env)
        env.step(expert.next_target(t)[0])
    return tracker


@pytest.mark.parametrize("motion", ["picking", "consecutive"])
def test_dropped_object_is_rejected(motion: str) -> None:
    env = _env(motion)
    T = EPISODE_LENGTH[motion]
    tracker = _run_expert(env, motion, T - 1)
    assert picked(env) and tracker.success(env)
    # open the gripper at the end: the object falls
    target = env.joint().copy()
    target[7] = 0.08
    for _ in range(10):
        env.step(target)
    assert lift_height(env) < 0.05
    assert not picked(env)
    assert not tracker.success(env)


def test_lifted_without_fingers_is_not_picked() -> None:
    env = _env("picking")
    adr = env.model.joint("object").qposadr[0]
    env.data.qpos[adr + 2] += 0.2  # held in the air by the test, not by the gripper
    import mujoco

    mujoco.mj_forward(env.model, env.data)
    assert lift_height(env) > 0.05
    assert not picked(env)


def test_dragged_then_released_counts_and_pick_without_drag_does_not() -> None:
    env = _env("dragging")
    tracker = _run_expert(env, "dragging", EPISODE_LENGTH["dragging"] - 1)
    assert dragged(env) and tracker.success(env)
    # a consecutive judge on a close object that was never dragged: rejected
    env2 = _env("picking")
    tracker2 = SuccessTracker("consecutive")
    expert = ScriptedExpert(env2, "picking")
    for t in range(EPISODE_LENGTH["picking"] - 1):
        tracker2.update(env2)
        env2.step(expert.next_target(t)[0])
    assert picked(env2)
    assert not tracker2.success(env2)


def test_unknown_motion() -> None:
    with pytest.raises(ValueError, match="picking, dragging, consecutive"):
        SuccessTracker("throwing")
    assert np.isfinite(lift_height(_env("picking")))
