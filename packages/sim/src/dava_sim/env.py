"""``ToolUseEnv``: the MuJoCo tool-use task at 10 Hz with a 64x64 head camera.

Action: an 8-vector joint target, 7 arm angles [rad] + gripper opening [m] (finger
separation, 0 = closed, 0.08 = open). One ``step`` is one control step of 0.1 s = 50 physics
steps of 2 ms; the position-servo targets ramp linearly from the previous to the new target
over those 50 substeps (a first-order hold, as a real joint controller interpolates), which
keeps contacts calm without changing where the arm goes.

Everything the robot does to the object or the tool goes through contacts. The only state
the env ever writes directly is (a) the initial poses at ``reset`` and (b) a layout's
``RelocateEvent``: before control step ``k`` the experimenter's hand puts the *resting*
object at a new position (free joint set, velocities zeroed). An event is skipped (and
logged in ``event_log``) when the object is held by or touching the gripper.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from . import camera as cam
from .layouts import Layout, validate_layout
from .scene import (
    ARM_JOINTS,
    FINGER_JOINTS,
    GRIPPER_MAX_OPENING,
    JOINT_RANGES,
    OBJECT_REST_Z,
    build_scene_xml,
)

CONTROL_DT = 0.1  # [s], 10 Hz
PHYSICS_DT = 0.002  # [s]
SUBSTEPS = int(round(CONTROL_DT / PHYSICS_DT))
SETTLE_STEPS = 100  # physics steps after reset so that resting contacts settle (0.2 s)

# neutral pose: gripper tip at (0.30, 0, 0.35) pointing down, fingers open
NEUTRAL_JOINT = np.array([0.0, -0.23705, 0.0, 2.03416, 0.0, 1.34449, 0.0, GRIPPER_MAX_OPENING],
                         dtype=np.float32)
PRIVILEGED_KEYS = ("gripper_tip", "tool_blade", "tool_handle", "object")

_LO = np.array([r[0] for r in JOINT_RANGES] + [0.0])
_HI = np.array([r[1] for r in JOINT_RANGES] + [GRIPPER_MAX_OPENING])


@dataclass
class Observation:
    """What the models see: ``image`` (H,W,3) uint8 head camera, ``joint`` (8,) float32."""

    image: np.ndarray
    joint: np.ndarray


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class ToolUseEnv:
    """The tool-use task. ``image_size = (height, width)`` of the model image."""

    neutral_joint: np.ndarray = NEUTRAL_JOINT

    def __init__(self, layout: Layout, image_size: tuple[int, int] = (64, 64),
                 render: bool = True) -> None:
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.render_enabled = render
        self._models: dict[tuple[str, ...], mujoco.MjModel] = {}
        self._tools: tuple[str, ...] | None = None
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.event_log: list[dict[str, Any]] = []
        self.reset(layout)

    # ------------------------------------------------------------------ set-up
    def _load(self, tools: tuple[str, ...]) -> None:
        if tools == self._tools:
            return
        if tools not in self._models:
            self._models[tools] = mujoco.MjModel.from_xml_string(build_scene_xml(tools))
        self.close_renderers()
        self.model = self._models[tools]
        self.data = mujoco.MjData(self.model)
        self._tools = tools
        m = self.model
        self._arm_qadr = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._finger_qadr = np.array([m.joint(j).qposadr[0] for j in FINGER_JOINTS])
        self._obj_qadr = m.joint("object").qposadr[0]
        self._obj_dadr = m.joint("object").dofadr[0]
        self._obj_body = m.body("object").id
        self._tip_site = m.site("gripper_tip").id
        self._camera = m.camera("head").id
        self._finger_geoms = {m.body("finger_l").id: "l", m.body("finger_r").id: "r"}

    def reset(self, layout: Layout | None = None) -> Observation:
        """Place the arm at neutral and the bodies per ``layout`` (default: the last one)."""
        if layout is not None:
            validate_layout(layout)
            self.layout = layout
        lay = self.layout
        self._load(lay.tool_names)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qadr] = NEUTRAL_JOINT[:7]
        d.qpos[self._finger_qadr] = NEUTRAL_JOINT[7] / 2
        self._set_object(lay.object_x, lay.object_y)
        for i, t in enumerate(lay.tools):
            adr = m.joint(f"tool{i}").qposadr[0]
            d.qpos[adr:adr + 3] = (t.x, t.y, 0.0)
            d.qpos[adr + 3:adr + 7] = _yaw_quat(t.yaw)
        self._target = NEUTRAL_JOINT.astype(float).copy()
        self._apply_ctrl(self._target)
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=SETTLE_STEPS)
        self.step_index = 0
        self.event_log = []
        return self.observe()

    def _set_object(self, x: float, y: float) -> None:
        a = self._obj_qadr
        self.data.qpos[a:a + 7] = (x, y, OBJECT_REST_Z, 1.0, 0.0, 0.0, 0.0)
        self.data.qvel[self._obj_dadr:self._obj_dadr + 6] = 0.0

    def _apply_ctrl(self, target: np.ndarray) -> None:
        self.data.ctrl[:8] = target

    # ------------------------------------------------------------------ stepping
    def step(self, joint_target: np.ndarray) -> Observation:
        """Apply one 10 Hz control step towards ``joint_target`` (8,); returns the observation."""
        target = np.clip(np.asarray(joint_target, dtype=float).reshape(8), _LO, _HI)
        self._apply_events()
        start = self._target
        for k in range(1, SUBSTEPS + 1):
            self._apply_ctrl(start + (target - start) * (k / SUBSTEPS))
            mujoco.mj_step(self.model, self.data)
        self._target = target
        self.step_index += 1
        return self.observe()

    def _apply_events(self) -> None:
        for e in self.layout.events:
            if e.step != self.step_index:
                continue
            speed = np.linalg.norm(self.data.qvel[self._obj_dadr:self._obj_dadr + 3])
            if self.object_finger_contacts() or speed > 0.05:
                self.event_log.append({"step": e.step, "applied": False,
                                       "reason": "object not resting"})
                continue
            self._set_object(e.x, e.y)
            mujoco.mj_forward(self.model, self.data)
            self.event_log.append({"step": e.step, "applied": True})

    # ------------------------------------------------------------------ state access
    @property
    def command(self) -> np.ndarray:
        """The joint target (8,) of the last control step (the neutral pose after a reset),
        clipped to the servo ranges: 7 arm angles [rad] + the commanded finger separation [m]."""
        return self._target.copy()

    def joint(self) -> np.ndarray:
        """Observed joints (8,) float32: 7 arm angles [rad] + finger separation [m]."""
        q = self.data.qpos
        return np.concatenate([q[self._arm_qadr], [q[self._finger_qadr].sum()]]).astype(np.float32)

    def observe(self) -> Observation:
        h, w = self.image_size
        img = self.render() if self.render_enabled else np.zeros((h, w, 3), np.uint8)
        return Observation(image=img, joint=self.joint())

    def privileged(self) -> dict[str, np.ndarray]:
        """World positions (3,) [m] of gripper_tip, tool_blade, tool_handle (first tool; NaN
        without tools) and object (body centre)."""
        d = self.data
        out = {
            "gripper_tip": d.site_xpos[self._tip_site].copy(),
            "object": d.xpos[self._obj_body].copy(),
        }
        if self._tools:
            out["tool_blade"] = d.site("tool0_blade").xpos.copy()
            out["tool_handle"] = d.site("tool0_handle").xpos.copy()
        else:
            out["tool_blade"] = np.full(3, np.nan)
            out["tool_handle"] = np.full(3, np.nan)
        return {k: out[k] for k in PRIVILEGED_KEYS}

    def tool_pose(self, index: int = 0) -> tuple[np.ndarray, float]:
        """Handle-foot position (3,) [m] and yaw [rad] of tool ``index``."""
        body = self.data.body(f"tool{index}")
        quat = body.xquat
        yaw = float(np.arctan2(2 * (quat[0] * quat[3] + quat[1] * quat[2]),
                               1 - 2 * (quat[2] ** 2 + quat[3] ** 2)))
        return body.xpos.copy(), yaw

    def object_finger_contacts(self) -> set[str]:
        """Which fingers ('l', 'r') currently touch any geom of the object."""
        m, d = self.model, self.data
        found: set[str] = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            for a, b in ((b1, b2), (b2, b1)):
                if a == self._obj_body and b in self._finger_geoms:
                    found.add(self._finger_geoms[b])
        return found

    def warnings(self) -> dict[str, int]:
        """Non-zero MuJoCo warning counters since the last reset."""
        return {mujoco.mjtWarning(i).name: int(w.number)
                for i, w in enumerate(self.data.warning) if w.number}

    # ------------------------------------------------------------------ camera
    def render(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """Head-camera RGB (H,W,3) uint8; model image size unless given (videos)."""
        h = height or self.image_size[0]
        w = width or self.image_size[1]
        r = self._renderers.get((h, w))
        if r is None:
            r = mujoco.Renderer(self.model, height=h, width=w)
            self._renderers[(h, w)] = r
        r.update_scene(self.data, camera=self._camera)
        return r.render()

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (N,3) -> normalised image coordinates (N,2), x = col/W, y = row/H."""
        h, w = self.image_size
        return cam.project(self.model, self.data, self._camera, points, w, h)

    def camera_info(self) -> dict[str, Any]:
        h, w = self.image_size
        return cam.camera_info(self.model, self.data, self._camera, w, h)

    def close_renderers(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers = {}

    def close(self) -> None:
        self.close_renderers()
