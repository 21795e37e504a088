"""MJCF generation for the tool-use scene (paper Section IV, in MuJoCo).

World frame: the arm base sits at the origin on the table top (z = 0), x points away
from the robot into the workspace, z up. All lengths in metres, masses in kg.

The scene is generated as an XML string because a layout may hold any number of tools
(distractors); :func:`build_scene_xml` adds one free body per tool, named ``tool<i>``.

Contents
- table (box, top face at z = 0);
- 7-DoF arm built from capsules (axis pattern z-y-z-y-z-y-z, Panda-like link lengths),
  gravity-compensated links (``gravcomp``, as a real arm's controller does), joint position
  actuators with damping and armature;
- parallel-jaw gripper: two slide fingers coupled by a joint equality, driven through a
  fixed tendon whose length is the finger separation, so the 8th control is the opening [m];
- fixed camera ``head`` looking down at the workspace from across the table;
- spray-bottle object (cylinder body + neck + trigger head), 6.6 cm wide, the fully open
  gripper is 8 cm (the paper: "only little difference in width"); the finger pads are 6 cm
  wide, so a pick still holds with the bottle 2 cm off the planned grasp in any direction;
- tools that share one graspable vertical handle (a square post standing on the table) and
  differ in the part that touches the object: ``squeegee`` (trained, white), ``l_hook``,
  ``rake``, ``long_t`` (untrained). The squeegee's bar runs above the bottle's top so the
  blade can be put beyond the object and pulled back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# --- dimensions shared with the layouts, the expert and the success predicates ---------
TABLE_TOP_Z = 0.0
OBJECT_RADIUS = 0.033  # bottle body radius: 6.6 cm wide vs 8 cm fully open gripper
OBJECT_BODY_HEIGHT = 0.085
OBJECT_TOP_Z = 0.115  # top of the trigger head
OBJECT_REST_Z = OBJECT_BODY_HEIGHT / 2  # height of the object body frame when resting
GRIPPER_MAX_OPENING = 0.08  # finger separation [m]
FINGER_LENGTH = 0.08
# Pad half-width along the hand's x (across the closing direction). 6 cm pads: with 2.4 cm ones a
# bottle 1.5 cm off-centre along the pads was squeezed out sideways (planned pick moved 0.5 cm
# at a time: +-1 cm held, against +-2 cm with these), a precision no 64x64-pixel policy reaches
# (one pixel is ~1 cm on the table). The opening, what the paper describes, is unchanged.
FINGER_HALF_WIDTH = 0.03
TIP_SITE_FROM_END = 0.01  # gripper_tip site sits 1 cm above the fingertip ends
HANDLE_HALF = 0.012  # square handle post, half side
HANDLE_HEIGHT = 0.15
BAR_Z = (0.135, 0.15)  # bar bottom / top: above OBJECT_TOP_Z so the bottle passes under
BLADE_HEIGHT = 0.035
HANDLE_SITE_Z = 0.11  # privileged "tool_handle" point on the handle

ARM_JOINTS = tuple(f"j{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_l", "finger_r")

# joint ranges [rad] (j4 kept away from the straight-arm singularity)
JOINT_RANGES = (
    (-2.9, 2.9),
    (-1.76, 1.76),
    (-2.9, 2.9),
    (0.05, 3.0),
    (-2.9, 2.9),
    (-1.2, 3.0),
    (-2.9, 2.9),
)
# position-servo stiffness [N m / rad] and damping per arm joint
ARM_KP = (2500, 2500, 1500, 1500, 800, 600, 400)
ARM_KV = (150, 150, 90, 90, 40, 30, 20)

# colours (rgba): similar brightness ranges on purpose, so they are distinguishable but
# not trivially separable by one channel threshold
RGBA_TABLE = "0.62 0.52 0.42 1"
RGBA_ARM = "0.86 0.86 0.84 1"
RGBA_ARM_DARK = "0.35 0.35 0.38 1"
RGBA_FINGER = "0.55 0.56 0.6 1"
RGBA_BOTTLE = "0.55 0.72 0.86 1"
RGBA_BOTTLE_HEAD = "0.9 0.9 0.92 1"
RGBA_SQUEEGEE = "0.93 0.93 0.88 1"
RGBA_SQUEEGEE_BLADE = "0.4 0.4 0.42 1"


@dataclass(frozen=True)
class ToolSpec:
    """Geometry of one tool, in the tool frame (origin: handle foot, +x towards the blade).

    ``parts`` are boxes ``(cx, cy, cz, hx, hy, hz, rgba, mass)``; ``blade`` is the tool-frame
    point reported as ``tool_blade``.
    """

    name: str
    parts: tuple[tuple[float, float, float, float, float, float, str, float], ...]
    blade: tuple[float, float, float]
    footprint: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax in tool frame


def _handle_and_bar(length: float, rgba: str) -> list[tuple]:
    h = HANDLE_HEIGHT
    bz0, bz1 = BAR_Z
    return [
        # handle post: the grasped part, heaviest so that the held tool hangs balanced
        (0.0, 0.0, h / 2, HANDLE_HALF, HANDLE_HALF, h / 2, rgba, 0.14),
        # bar over the object
        (length / 2, 0.0, (bz0 + bz1) / 2, length / 2, 0.008, (bz1 - bz0) / 2, rgba, 0.02),
        # post down from the bar's far end to the blade
        (length, 0.0, (BLADE_HEIGHT + bz0) / 2, 0.006, 0.008, (bz0 - BLADE_HEIGHT) / 2, rgba,
         0.01),
    ]


def _squeegee() -> ToolSpec:
    L = 0.20
    parts = _handle_and_bar(L, RGBA_SQUEEGEE) + [
        (L, 0.0, BLADE_HEIGHT / 2, 0.006, 0.08, BLADE_HEIGHT / 2, RGBA_SQUEEGEE_BLADE, 0.03),
    ]
    return ToolSpec("squeegee", tuple(parts), (L, 0.0, BLADE_HEIGHT / 2),
                    (-HANDLE_HALF, L + 0.006, -0.08, 0.08))


def _l_hook() -> ToolSpec:
    L, rgba = 0.20, "0.9 0.5 0.12 1"
    parts = _handle_and_bar(L, rgba) + [
        (L, -0.06, BLADE_HEIGHT / 2, 0.006, 0.065, BLADE_HEIGHT / 2, rgba, 0.03),
    ]
    return ToolSpec("l_hook", tuple(parts), (L, -0.06, BLADE_HEIGHT / 2),
                    (-HANDLE_HALF, L + 0.006, -0.125, 0.008))


def _rake() -> ToolSpec:
    L, rgba = 0.21, "0.22 0.36 0.8 1"
    parts = _handle_and_bar(L, rgba) + [
        (L, 0.0, BLADE_HEIGHT - 0.006, 0.006, 0.09, 0.006, rgba, 0.015),
    ]
    for k in range(5):  # teeth
        y = -0.08 + 0.04 * k
        parts.append((L, y, (BLADE_HEIGHT - 0.012) / 2, 0.005, 0.005,
                      (BLADE_HEIGHT - 0.012) / 2, rgba, 0.003))
    return ToolSpec("rake", tuple(parts), (L, 0.0, BLADE_HEIGHT / 2),
                    (-HANDLE_HALF, L + 0.006, -0.09, 0.09))


def _long_t() -> ToolSpec:
    L, rgba = 0.30, "0.2 0.6 0.3 1"
    parts = _handle_and_bar(L, rgba) + [
        (L, 0.0, BLADE_HEIGHT / 2, 0.005, 0.045, BLADE_HEIGHT / 2, rgba, 0.02),
    ]
    return ToolSpec("long_t", tuple(parts), (L, 0.0, BLADE_HEIGHT / 2),
                    (-HANDLE_HALF, L + 0.005, -0.045, 0.045))


TOOLS: dict[str, ToolSpec] = {t.name: t for t in (_squeegee(), _l_hook(), _rake(), _long_t())}
TOOL_NAMES: tuple[str, ...] = tuple(TOOLS)
TRAINED_TOOL = "squeegee"


def tool_spec(name: str) -> ToolSpec:
    """The :class:`ToolSpec` of ``name``; ValueError listing the valid names otherwise."""
    if name not in TOOLS:
        raise ValueError(f"unknown tool {name!r}; valid tools: {', '.join(TOOL_NAMES)}")
    return TOOLS[name]


def _f(*v: float) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def look_at_xyaxes(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera ``xyaxes`` (6,) for a camera at ``pos`` looking at ``target`` (world z up)."""
    fwd = target - pos
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return np.concatenate([right, up])


# The camera faces the arm from across the table: a camera behind the arm would see mostly
# the arm's upper links (tried), this one sees gripper, object and tool unoccluded.
# Framed on the workspace (no sky above the table): high and steep so that the neutral
# gripper (top edge) and the farthest object (bottom) both fit at fovy 42. The bottle spans
# ~6 px of the 64x64 image (4 px in the first, wider framing, where the attention could not
# find it).
CAMERA_POS = np.array([0.86, 0.1, 0.95])
CAMERA_TARGET = np.array([0.50, 0.1, 0.1])
CAMERA_FOVY = 42.0


def _arm_xml() -> str:
    # (body name, offset along parent z, joint axis, capsule length, radius, mass)
    links = [
        ("link1", 0.15, "0 0 1", 0.183, 0.06, 3.0),
        ("link2", 0.183, "0 1 0", 0.16, 0.06, 3.0),
        ("link3", 0.16, "0 0 1", 0.156, 0.055, 2.5),
        ("link4", 0.156, "0 1 0", 0.184, 0.05, 2.5),
        ("link5", 0.184, "0 0 1", 0.2, 0.045, 2.0),
        ("link6", 0.2, "0 1 0", 0.06, 0.045, 1.5),
        ("link7", 0.06, "0 0 1", 0.04, 0.04, 0.6),
    ]
    open_tags, close_tags = [], []
    for i, (name, off, axis, length, rad, mass) in enumerate(links):
        lo, hi = JOINT_RANGES[i]
        rgba = RGBA_ARM if i % 2 == 0 else RGBA_ARM_DARK
        open_tags.append(
            f'<body name="{name}" pos="0 0 {off}" gravcomp="1">'
            f'<joint name="j{i + 1}" axis="{axis}" range="{lo} {hi}"'
            f' damping="{2.0 if i < 4 else 1.0}"'
            f' armature="{0.1 if i < 4 else 0.05}"/>'
            f'<geom class="arm" type="capsule" fromto="0 0 0 0 0 {length}" size="{rad}"'
            f' mass="{mass}" rgba="{rgba}"/>'
        )
        close_tags.append("</body>")
    fz = 0.024  # finger base in the hand frame
    fh = FINGER_LENGTH / 2
    tip_z = fz + FINGER_LENGTH - TIP_SITE_FROM_END
    hand = f"""
<body name="hand" pos="0 0 0.05" gravcomp="1">
  <geom class="arm" type="box" pos="0 0 0.012" size="0.025 0.055 0.012" mass="0.6"
        rgba="{RGBA_ARM_DARK}"/>
  <site name="gripper_tip" pos="0 0 {tip_z}" size="0.004" rgba="1 0 0 0"/>
  <body name="finger_l" pos="0 0 {fz}" gravcomp="1">
    <joint name="finger_l" type="slide" axis="0 1 0" range="0 0.04" damping="5" armature="0.05"/>
    <geom class="finger" pos="0 0.006 {fh}" size="{FINGER_HALF_WIDTH} 0.006 {fh}"/>
  </body>
  <body name="finger_r" pos="0 0 {fz}" gravcomp="1">
    <joint name="finger_r" type="slide" axis="0 -1 0" range="0 0.04" damping="5" armature="0.05"/>
    <geom class="finger" pos="0 -0.006 {fh}" size="{FINGER_HALF_WIDTH} 0.006 {fh}"/>
  </body>
</body>"""
    return "".join(open_tags) + hand + "".join(reversed(close_tags))


def _object_xml() -> str:
    h = OBJECT_BODY_HEIGHT
    return f"""
<body name="object" pos="0.45 0 {OBJECT_REST_Z}">
  <freejoint name="object"/>
  <geom name="object_body" class="prop" type="cylinder" size="{OBJECT_RADIUS} {h / 2}" mass="0.22"
        rgba="{RGBA_BOTTLE}"/>
  <geom name="object_neck" class="prop" type="cylinder" pos="0 0 {h / 2 + 0.0075}"
        size="0.014 0.0075"
        mass="0.01" rgba="{RGBA_BOTTLE_HEAD}"/>
  <geom name="object_head" class="prop" type="box" pos="0.006 0 {OBJECT_TOP_Z - h / 2 - 0.0075}"
        size="0.02 0.012 0.0075" mass="0.01" rgba="{RGBA_BOTTLE_HEAD}"/>
</body>"""


def _tool_xml(index: int, spec: ToolSpec) -> str:
    geoms = []
    for k, (cx, cy, cz, hx, hy, hz, rgba, mass) in enumerate(spec.parts):
        geoms.append(
            f'<geom name="tool{index}_g{k}" class="prop" type="box" pos="{_f(cx, cy, cz)}"'
            f' size="{_f(hx, hy, hz)}" mass="{mass}" rgba="{rgba}"/>'
        )
    # the tool starts far away; the env places it from the layout at reset
    return (
        f'<body name="tool{index}" pos="{0.4 + 0.3 * index} {0.6 + 0.2 * index} 0.0005">'
        f'<freejoint name="tool{index}"/>{"".join(geoms)}'
        f'<site name="tool{index}_blade" pos="{_f(*spec.blade)}" size="0.004" rgba="0 0 0 0"/>'
        f'<site name="tool{index}_handle" pos="0 0 {HANDLE_SITE_Z}" size="0.004" rgba="0 0 0 0"/>'
        "</body>"
    )


def build_scene_xml(tools: tuple[str, ...] | list[str] = (TRAINED_TOOL,),
                    markers: tuple[tuple[float, float, float], ...] = (),
                    marker_radius: float = 0.012) -> str:
    """MJCF string of the scene with one free body per entry of ``tools``.

    ``markers`` adds small red visual-only spheres at fixed world points (for tests of the
    camera projection). Raises ValueError on an unknown tool name.
    """
    specs = [tool_spec(n) for n in tools]
    xy = look_at_xyaxes(CAMERA_POS, CAMERA_TARGET)
    marker_xml = "".join(
        f'<geom name="marker{i}" type="sphere" pos="{_f(*p)}" size="{marker_radius}" rgba="1 0 0 1"'
        ' contype="0" conaffinity="0"/>'
        for i, p in enumerate(markers)
    )
    act = "".join(
        f'<position name="a{i + 1}" joint="j{i + 1}" kp="{ARM_KP[i]}" kv="{ARM_KV[i]}"'
        f' ctrlrange="{JOINT_RANGES[i][0]} {JOINT_RANGES[i][1]}"/>'
        for i in range(7)
    )
    return f"""<mujoco model="dava_tool_use">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <!-- shadows cost ~50x; MSAA x2 and coarser capsule meshes keep a 64x64 frame under 1 ms -->
    <quality shadowsize="0" offsamples="2" numslices="12" numstacks="6"/>
    <global offwidth="640" offheight="640"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001"/>
    <default class="arm"><geom contype="2" conaffinity="1" friction="0.5"/></default>
    <default class="finger">
      <!-- high friction pads, torsional friction for holding a grasp against twisting -->
      <geom type="box" contype="1" conaffinity="1" condim="4" friction="1.5 0.02 0.0001"
            rgba="{RGBA_FINGER}" mass="0.05" priority="1"/>
    </default>
    <default class="prop">
      <geom contype="1" conaffinity="1" condim="4" friction="0.5 0.005 0.0001"/>
    </default>
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="0.5 0 2" dir="-0.2 0.1 -1" diffuse="0.5 0.5 0.5"
           castshadow="false"/>
    <geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.66 0.02" rgba="{RGBA_TABLE}"
          contype="1" conaffinity="1" condim="3" friction="0.3 0.005 0.0001"/>
    <camera name="head" pos="{_f(*CAMERA_POS)}" xyaxes="{_f(*xy)}" fovy="{CAMERA_FOVY}"/>
    <body name="base" pos="0 0 0">
      <geom class="arm" type="cylinder" pos="0 0 0.075" size="0.08 0.075" mass="5"
            rgba="{RGBA_ARM_DARK}"/>
      {_arm_xml()}
    </body>
    {_object_xml()}
    {"".join(_tool_xml(i, s) for i, s in enumerate(specs))}
    {marker_xml}
  </worldbody>
  <contact><exclude body1="finger_l" body2="finger_r"/></contact>
  <tendon>
    <!-- length = finger separation [m] -->
    <fixed name="opening">
      <joint joint="finger_l" coef="1"/><joint joint="finger_r" coef="1"/>
    </fixed>
  </tendon>
  <equality><joint joint1="finger_l" joint2="finger_r" polycoef="0 1 0 0 0"/></equality>
  <actuator>
    {act}
    <!-- force-limited so that grasp force is ~35 N whatever the held width -->
    <position name="gripper" tendon="opening" kp="2000" kv="40" ctrlrange="0 {GRIPPER_MAX_OPENING}"
              forcerange="-35 35"/>
  </actuator>
</mujoco>
"""
