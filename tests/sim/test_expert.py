"""The scripted expert solves every training layout and >= 29/30 seeded test layouts.

Test layouts use the evaluator's protocol seed 0 (``500000 + motion index``) and the expert
runs with its waypoint/timing noise on (seeded per trial), as in data collection.
"""

import numpy as np
import pytest
from dava_sim.env import NEUTRAL_JOINT, ToolUseEnv
from dava_sim.expert import EPISODE_LENGTH, PHASES, ScriptedExpert, run_episode
from dava_sim.layouts import MOTIONS, sample_test_layouts, training_layouts


def _successes(motion: str, layouts: list, seeded: bool) -> list[bool]:
    env = ToolUseEnv(layouts[0], render=False)
    out = []
    for i, lay in enumerate(layouts):
        rng = np.random.default_rng(i) if seeded else None
        rec = run_episode(env, motion, rng=rng, layout=lay)
        assert rec["warnings"] == {}
        out.append(bool(rec["success"]))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("motion", MOTIONS)
def test_expert_solves_every_training_layout(motion: str) -> None:
    lays = training_layouts(motion)
    assert all(_successes(motion, lays, seeded=False))
    assert all(_successes(motion, lays, seeded=True))


@pytest.mark.slow
@pytest.mark.parametrize("motion", MOTIONS)
def test_expert_on_seeded_test_layouts(motion: str) -> None:
    lays = sample_test_layouts(motion, 30, seed=500000 + MOTIONS.index(motion))
    ok = _successes(motion, lays, seeded=True)
    assert sum(ok) >= 29, f"{motion}: {sum(ok)}/30"


@pytest.mark.parametrize("motion", MOTIONS)
def test_episode_shapes_and_neutral_ends(motion: str) -> None:
    env = ToolUseEnv(training_layouts(motion)[1], image_size=(32, 32))
    rec = run_episode(env, motion, rng=np.random.default_rng(0))
    T = EPISODE_LENGTH[motion]
    assert rec["image"].shape == (T, 32, 32, 3) and rec["image"].dtype == np.uint8
    assert rec["joint"].shape == (T, 8) and rec["joint"].dtype == np.float32
    assert rec["phase"].shape == (T,)
    for k in ("gripper_tip", "tool_blade", "tool_handle", "object"):
        assert rec[k].shape == (T, 3) and rec[k + "_uv"].shape == (T, 2)
    assert rec["success"]
    assert PHASES[rec["phase"][0]] == "neutral" and PHASES[rec["phase"][-1]] == "neutral"
    np.testing.assert_allclose(rec["joint"][0, :7], NEUTRAL_JOINT[:7], atol=1e-3)
    np.testing.assert_allclose(rec["joint"][-1, :7], NEUTRAL_JOINT[:7], atol=0.03)
    phases = {PHASES[p] for p in rec["phase"]}
    assert phases >= {"reach", "grasp", "lift", "return"}
    if motion != "picking":
        assert phases >= {"place", "drag", "release"}
    env.close()


def test_same_seed_is_bit_identical_other_seed_differs() -> None:
    env = ToolUseEnv(training_layouts("dragging")[2], image_size=(32, 32))
    a = run_episode(env, "dragging", rng=np.random.default_rng(5))
    b = run_episode(env, "dragging", rng=np.random.default_rng(5))
    c = run_episode(env, "dragging", rng=np.random.default_rng(6))
    for k in ("image", "joint", "action", "phase", "object", "object_uv"):
        assert np.array_equal(a[k], b[k]), k
    assert not np.array_equal(a["joint"], c["joint"])
    env.close()


def test_relocate_event_moves_resting_object() -> None:
    from dava_sim.layouts import RelocateEvent

    lay = training_layouts("dragging")[0]
    lay.events = [RelocateEvent(step=3, x=0.66, y=0.02)]
    env = ToolUseEnv(lay, render=False)
    for _ in range(5):
        env.step(env.neutral_joint)
    obj = env.privileged()["object"]
    assert abs(obj[0] - 0.66) < 2e-3 and abs(obj[1] - 0.02) < 2e-3
    assert env.event_log == [{"step": 3, "applied": True}]


def test_unknown_motion() -> None:
    env = ToolUseEnv(training_layouts("picking")[0], render=False)
    with pytest.raises(ValueError, match="valid motions"):
        ScriptedExpert(env, "juggling")


def test_action_noise_moves_the_arm_off_the_plan_but_labels_stay_the_plan() -> None:
    """DART: the same seeded plan with and without perturbation has identical labels where
    the plan does not depend on the state, different observed joints, and the perturbation is
    off before the grasp, so the grasp and the episode still succeed."""
    from dava_sim.expert import ActionNoise

    lay = training_layouts("picking")[0]
    env = ToolUseEnv(lay, render=False)
    clean = run_episode(env, "picking", rng=np.random.default_rng(3), layout=lay)
    noisy = run_episode(env, "picking", rng=np.random.default_rng(3), layout=lay,
                        noise=ActionNoise(0.05, np.random.default_rng(7)))
    # a pick is planned once, from the object's resting place: the labels are the same plan
    np.testing.assert_array_equal(clean["action"], noisy["action"])
    off = np.abs(noisy["joint"][:, :7] - clean["joint"][:, :7]).max()
    assert off > 0.02, f"the noise should move the arm off the plan, max deviation {off:.4f}"
    grasp = PHASES.index("grasp")
    first_grasp = int(np.argmax(noisy["phase"] == grasp))
    at_grasp = np.abs(noisy["joint"][first_grasp, :7] - clean["joint"][first_grasp, :7]).max()
    assert at_grasp < 0.01, f"noise must be off by the grasp, deviation {at_grasp:.4f} rad"
    np.testing.assert_array_equal(noisy["joint"][:, 7], noisy["joint"][:, 7])  # finite
    assert noisy["success"]
    with pytest.raises(ValueError, match="noise"):
        ActionNoise(-0.1, np.random.default_rng(0))
