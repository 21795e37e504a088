"""Every MJCF variant compiles and survives 1 s of random control without MuJoCo warnings."""

import mujoco
import numpy as np
import pytest
from dava_sim.scene import TOOL_NAMES, build_scene_xml, tool_spec


@pytest.mark.parametrize("tools", [(name,) for name in TOOL_NAMES] + [TOOL_NAMES, ()])
def test_scene_compiles_and_steps_without_warnings(tools: tuple[str, ...]) -> None:
    model = mujoco.MjModel.from_xml_string(build_scene_xml(tools))
    data = mujoco.MjData(model)
    # spread the tools out so that they do not start interpenetrating
    for i in range(len(tools)):
        adr = model.joint(f"tool{i}").qposadr[0]
        data.qpos[adr:adr + 3] = (0.35 + 0.06 * i, 0.2 + 0.15 * i - 0.5 * (i % 2), 0.0)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    steps = int(round(1.0 / model.opt.timestep))
    for k in range(steps):
        if k % 50 == 0:  # new random target at 10 Hz
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos))
    assert abs(model.opt.timestep - 0.002) < 1e-12


def test_unknown_tool_lists_valid_names() -> None:
    with pytest.raises(ValueError) as exc:
        build_scene_xml(("spoon",))
    for name in TOOL_NAMES:
        assert name in str(exc.value)
    with pytest.raises(ValueError, match="squeegee"):
        tool_spec("hammer")


def test_gripper_is_only_a_little_wider_than_the_object() -> None:
    from dava_sim.scene import GRIPPER_MAX_OPENING, OBJECT_RADIUS

    assert 0.0 < GRIPPER_MAX_OPENING - 2 * OBJECT_RADIUS <= 0.02
    assert len(TOOL_NAMES) >= 4


def test_no_welds_or_mocap() -> None:
    model = mujoco.MjModel.from_xml_string(build_scene_xml(TOOL_NAMES))
    assert model.nmocap == 0
    # the only equality couples the two fingers
    assert model.neq == 1 and model.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    for body in ("object", "tool0"):
        jnt = model.body(body).jntadr[0]
        assert model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE
