"""Table II computed: role assignment on synthetic records whose answer is known."""

import numpy as np
import pytest
from dava_core.analysis.attention_roles import assign_roles, demo_motion_types
from dava_sim.dataset import Episode

PHASES = ["neutral", "reach", "grasp", "lift", "place", "drag", "release", "return"]


def _episode(rng: np.random.Generator, motion: str, phases: list[int]) -> Episode:
    t = len(phases)
    priv = {}
    for name in ("gripper_tip", "object", "tool_blade", "tool_handle"):
        start = rng.uniform(0.1, 0.9, 2)
        path = start + np.linspace(0, 1, t)[:, None] * rng.uniform(-0.3, 0.3, 2)
        priv[f"{name}_uv"] = np.clip(path, 0, 1).astype(np.float32)
    return Episode(motion=motion, image=np.zeros((t, 8, 8, 3), np.uint8),
                   joint=np.zeros((t, 8), np.float32), action=np.zeros((t, 8), np.float32),
                   phase=np.asarray(phases, np.int8), privileged=priv, layout={}, seed=0,
                   name=f"{motion}_{rng.integers(1000)}")


def test_consecutive_is_dragging_until_neutral_after_the_release() -> None:
    rng = np.random.default_rng(0)
    # neutral, reach, grasp, drag, release, return, neutral, reach, grasp, lift
    ep = _episode(rng, "consecutive", [0, 1, 2, 5, 6, 7, 0, 1, 2, 3])
    types = demo_motion_types(ep, PHASES)
    assert list(types) == ["dragging"] * 6 + ["picking"] * 4
    assert set(demo_motion_types(_episode(rng, "picking", [0, 1, 2]), PHASES)) == {"picking"}
    with pytest.raises(ValueError, match="release"):
        demo_motion_types(_episode(rng, "consecutive", [0, 1, 2]), PHASES)


def test_a_follower_is_appearance_based_and_a_switcher_role_based() -> None:
    rng = np.random.default_rng(1)
    eps, coords, types = [], [], []
    for motion in ("picking", "dragging", "picking", "dragging"):
        ep = _episode(rng, motion, [1] * 20)
        t = ep.length
        c = np.empty((t, 3, 2), np.float32)
        c[:, 0] = ep.privileged["object_uv"]  # always the object
        # the end effector while picking, the tool's blade while dragging
        c[:, 1] = ep.privileged["gripper_tip_uv" if motion == "picking" else "tool_blade_uv"]
        c[:, 2] = (0.0, 1.0)  # a corner: follows nothing
        eps.append(ep), coords.append(c), types.append(demo_motion_types(ep, PHASES))
    table = assign_roles(coords, eps, types, radius=0.05)
    got = [(table.roles[h]["picking"].target, table.roles[h]["dragging"].target)
           for h in range(3)]
    assert got[0] == ("object", "object") and table.kind(0) == "appearance"
    assert got[1] == ("gripper", "tool") and table.kind(1) == "role"
    assert table.kind(2) == "-" and table.role_based() == 1
    assert table.roles[0]["picking"].share_within == 1.0
    frame = table.frame("m", "demos")
    assert list(frame["head"]) == [0, 1, 2]
    assert list(frame["paper_picking"]) == ["tool", "gripper", "object"]
    assert list(frame["kind"]) == ["appearance", "role", "-"]


def test_mismatched_inputs_are_named() -> None:
    rng = np.random.default_rng(2)
    ep = _episode(rng, "picking", [1] * 5)
    with pytest.raises(ValueError, match="one coordinate array"):
        assign_roles([np.zeros((5, 2, 2))], [ep], [])
