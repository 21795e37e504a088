"""Layouts: where the object and the tool(s) start, plus optional events.

Positions are world-frame table coordinates [m] (robot base at the origin, x away from the
robot); ``yaw`` [rad] is the tool's heading (handle -> blade direction, 0 = +x). A tool's
``(x, y)`` is its handle foot, the part the gripper grasps.

Training set (paper Section IV-C: 4 close + 4 distant object positions, 4 tool positions,
12 sequences per motion): the 4 object positions of a motion are paired with 3 of the 4 tool
positions each (object ``i`` with tools ``i, i+1, i+2 mod 4``), so that every object and every
tool position appears 3 times. Picking uses the close positions; dragging and consecutive
use the distant ones.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .scene import OBJECT_RADIUS, TOOL_NAMES, TOOLS, TRAINED_TOOL

MOTIONS: tuple[str, ...] = ("picking", "dragging", "consecutive")


class LayoutError(ValueError):
    """A layout that cannot be simulated; the message names the offending item."""


@dataclass(frozen=True)
class Region:
    """Axis-aligned rectangle on the table, ``x = (min, max)``, ``y = (min, max)`` [m]."""

    x: tuple[float, float]
    y: tuple[float, float]

    def contains(self, px: float, py: float) -> bool:
        return self.x[0] <= px <= self.x[1] and self.y[0] <= py <= self.y[1]


# object ranges: close = directly pickable, distant = beyond top-down reach, needs the tool
CLOSE_RANGE = Region(x=(0.39, 0.51), y=(-0.08, 0.08))
# distant y span is narrower than the close one: a pulled object drifts a few mm sideways
DISTANT_RANGE = Region(x=(0.62, 0.72), y=(-0.07, 0.07))
TOOL_RANGE = Region(x=(0.38, 0.50), y=(0.21, 0.31))
TOOL_YAW_RANGE = (-0.1, 0.1)
# where anything may stand: the table area the arm reaches (handles) or sees (the rest)
WORKSPACE = Region(x=(0.25, 0.85), y=(-0.62, 0.45))
# the object centre must be reachable top-down or draggable; beyond this it is out of reach
OBJECT_WORKSPACE = Region(x=(0.30, 0.75), y=(-0.15, 0.15))
HANDLE_WORKSPACE = Region(x=(0.30, 0.60), y=(-0.50, 0.35))
# distractor tools stand in rows on the far side (negative y) of the workspace
DISTRACTOR_SLOTS = (Region(x=(0.31, 0.36), y=(-0.28, -0.24)),
                    Region(x=(0.31, 0.36), y=(-0.47, -0.44)))

CLOSE_POSITIONS = ((0.42, -0.05), (0.42, 0.05), (0.48, -0.05), (0.48, 0.05))
DISTANT_POSITIONS = ((0.645, -0.05), (0.645, 0.05), (0.695, -0.05), (0.695, 0.05))
TOOL_POSITIONS = ((0.40, 0.23), (0.40, 0.29), (0.48, 0.23), (0.48, 0.29))
MIN_TEST_DISTANCE = 0.03  # test positions keep this far from every training position [m]


@dataclass
class ToolPlacement:
    """One tool on the table: kind, handle foot ``(x, y)`` [m], heading ``yaw`` [rad]."""

    name: str
    x: float
    y: float
    yaw: float = 0.0


@dataclass
class RelocateEvent:
    """The experimenter moves the resting object to ``(x, y)`` before control step ``step``."""

    step: int
    x: float
    y: float


@dataclass
class Layout:
    """Initial object position, the tools (first = the one the expert uses), events."""

    object_x: float
    object_y: float
    tools: list[ToolPlacement] = field(default_factory=list)
    events: list[RelocateEvent] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Layout:
        try:
            return cls(
                object_x=float(d["object_x"]),
                object_y=float(d["object_y"]),
                tools=[ToolPlacement(str(t["name"]), float(t["x"]), float(t["y"]),
                                     float(t.get("yaw", 0.0))) for t in d.get("tools", [])],
                events=[RelocateEvent(int(e["step"]), float(e["x"]), float(e["y"]))
                        for e in d.get("events", [])],
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise LayoutError(f"malformed layout record {d!r}: {exc}") from exc

    @property
    def tool_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tools)


def save_layouts(path: str | Path, layouts: list[Layout], motion: str | None = None) -> None:
    """Write ``layouts`` to ``.yaml``/``.yml``/``.json`` (chosen by suffix); ``motion``, when
    given, is recorded so that ``dava-eval --layouts FILE`` evaluates the file for it."""
    path = Path(path)
    if motion is not None and motion not in MOTIONS:
        raise LayoutError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
    records: dict[str, Any] = {} if motion is None else {"motion": motion}
    records["layouts"] = [lay.to_dict() for lay in layouts]
    if path.suffix in (".yaml", ".yml"):
        path.write_text(yaml.safe_dump(records, sort_keys=False))
    elif path.suffix == ".json":
        path.write_text(json.dumps(records, indent=1))
    else:
        raise ValueError(f"layout file {path}: use .yaml, .yml or .json")


def load_layouts(path: str | Path) -> list[Layout]:
    """Read a layout file written by :func:`save_layouts` (a list or ``{layouts: [...]}``)."""
    return load_layout_set(path)[0]


def load_layout_set(path: str | Path) -> tuple[list[Layout], str | None]:
    """A layout file's layouts and the motion it records (None when it records none)."""
    path = Path(path)
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        data = yaml.safe_load(text)
    elif path.suffix == ".json":
        data = json.loads(text)
    else:
        raise ValueError(f"layout file {path}: use .yaml, .yml or .json")
    motion = None
    if isinstance(data, dict):
        motion = data.get("motion")
        if motion is not None and motion not in MOTIONS:
            raise LayoutError(f"layout file {path}: unknown motion {motion!r}; valid motions: "
                              f"{', '.join(MOTIONS)}")
        data = data.get("layouts")
    if not isinstance(data, list):
        raise LayoutError(f"layout file {path}: expected a list of layouts")
    layouts = [Layout.from_dict(d) for d in data]
    for i, lay in enumerate(layouts):
        try:
            validate_layout(lay)
        except LayoutError as exc:
            raise LayoutError(f"layout file {path}, layout {i}: {exc}") from exc
    return layouts, motion


def _footprint_corners(t: ToolPlacement) -> np.ndarray:
    x0, x1, y0, y1 = TOOLS[t.name].footprint
    c, s = np.cos(t.yaw), np.sin(t.yaw)
    local = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([t.x, t.y])


def _tool_parts_world(t: ToolPlacement) -> list[np.ndarray]:
    """Table footprints (corner arrays (4,2)) of the parts of ``t`` standing on the table."""
    c, s = np.cos(t.yaw), np.sin(t.yaw)
    rot = np.array([[c, s], [-s, c]])
    out = []
    for cx, cy, cz, hx, hy, hz, *_ in TOOLS[t.name].parts:
        if cz - hz > 0.05:  # the bar runs above the bottle: objects may pass under it
            continue
        local = np.array([[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy],
                          [cx - hx, cy + hy]])
        out.append(local @ rot + np.array([t.x, t.y]))
    return out


def _poly_disc_overlap(poly: np.ndarray, centre: np.ndarray, radius: float) -> bool:
    """Whether convex polygon (4,2) and a disc overlap (separating axes, with margin)."""
    for i in range(4):
        a, b = poly[i], poly[(i + 1) % 4]
        if np.linalg.norm(centre - _closest_on_segment(a, b, centre)) < radius:
            return True
    # centre inside the polygon
    signs = [_cross2(poly[(i + 1) % 4] - poly[i], centre - poly[i]) for i in range(4)]
    return all(sg >= 0 for sg in signs) or all(sg <= 0 for sg in signs)


def _cross2(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _closest_on_segment(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    d = b - a
    u = np.clip(np.dot(p - a, d) / max(np.dot(d, d), 1e-12), 0.0, 1.0)
    return a + u * d


def _polys_overlap(p: np.ndarray, q: np.ndarray) -> bool:
    for poly in (p, q):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]])
            pa, qa = p @ axis, q @ axis
            if pa.max() < qa.min() or qa.max() < pa.min():
                return False
    return True


def validate_layout(layout: Layout) -> None:
    """Raise :class:`LayoutError` naming the item if ``layout`` cannot be simulated.

    Checks: known tool names; object and tool handles inside the reachable workspace; no
    overlap between the object and the tools' table footprints, nor between tools; event
    targets inside the workspace and free of tools.
    """
    for i, t in enumerate(layout.tools):
        if t.name not in TOOLS:
            raise LayoutError(
                f"tools[{i}]: unknown tool {t.name!r}; valid tools: {', '.join(TOOL_NAMES)}")
    if not OBJECT_WORKSPACE.contains(layout.object_x, layout.object_y):
        raise LayoutError(
            f"object at ({layout.object_x:.3f}, {layout.object_y:.3f}) is outside the reachable "
            f"workspace x={OBJECT_WORKSPACE.x}, y={OBJECT_WORKSPACE.y}")
    obj = np.array([layout.object_x, layout.object_y])
    margin = 0.005
    for i, t in enumerate(layout.tools):
        if not HANDLE_WORKSPACE.contains(t.x, t.y):
            raise LayoutError(
                f"tools[{i}] ({t.name}) handle at ({t.x:.3f}, {t.y:.3f}) is outside the reachable "
                f"workspace x={HANDLE_WORKSPACE.x}, y={HANDLE_WORKSPACE.y}")
        corners = _footprint_corners(t)
        if not all(WORKSPACE.contains(float(cx), float(cy)) for cx, cy in corners):
            raise LayoutError(f"tools[{i}] ({t.name}) extends beyond the table workspace")
        for part in _tool_parts_world(t):
            if _poly_disc_overlap(part, obj, OBJECT_RADIUS + margin):
                raise LayoutError(f"tools[{i}] ({t.name}) overlaps the object")
        for j in range(i):
            if _polys_overlap(corners, _footprint_corners(layout.tools[j])):
                raise LayoutError(f"tools[{i}] ({t.name}) overlaps tools[{j}] "
                                  f"({layout.tools[j].name})")
    for k, e in enumerate(layout.events):
        if e.step < 0:
            raise LayoutError(f"events[{k}]: negative step {e.step}")
        if not OBJECT_WORKSPACE.contains(e.x, e.y):
            raise LayoutError(f"events[{k}]: relocation target ({e.x:.3f}, {e.y:.3f}) is outside "
                              "the reachable workspace")


def _object_positions(motion: str) -> tuple[tuple[float, float], ...]:
    if motion not in MOTIONS:
        raise ValueError(f"unknown motion {motion!r}; valid motions: {', '.join(MOTIONS)}")
    return CLOSE_POSITIONS if motion == "picking" else DISTANT_POSITIONS


def training_layouts(motion: str, jitter: float = 0.0,
                     rng: np.random.Generator | None = None) -> list[Layout]:
    """The 12 training layouts of ``motion`` (see module doc for the pairing).

    ``jitter`` [m] adds uniform noise in ``[-jitter, jitter]`` to every position (``rng``
    required then; default no jitter, the exact trained positions).
    """
    objects = _object_positions(motion)
    if jitter > 0 and rng is None:
        rng = np.random.default_rng(0)
    out = []
    for i, (ox, oy) in enumerate(objects):
        for k in range(3):
            tx, ty = TOOL_POSITIONS[(i + k) % 4]
            if jitter > 0:
                assert rng is not None
                ox_, oy_, tx, ty = (v + rng.uniform(-jitter, jitter) for v in (ox, oy, tx, ty))
            else:
                ox_, oy_ = ox, oy
            out.append(Layout(ox_, oy_, [ToolPlacement(TRAINED_TOOL, tx, ty, 0.0)]))
    return out


def _far_from(p: tuple[float, float], points: tuple[tuple[float, float], ...]) -> bool:
    return all(np.hypot(p[0] - q[0], p[1] - q[1]) >= MIN_TEST_DISTANCE for q in points)


def _sample_point(rng: np.random.Generator, region: Region,
                  avoid: tuple[tuple[float, float], ...]) -> tuple[float, float]:
    for _ in range(10000):
        p = (float(rng.uniform(*region.x)), float(rng.uniform(*region.y)))
        if _far_from(p, avoid):
            return p
    raise RuntimeError("could not sample an untrained position")  # pragma: no cover


def sample_test_layouts(motion: str, n: int, seed: int, tool: str = TRAINED_TOOL,
                        distractors: tuple[str, ...] = ()) -> list[Layout]:
    """``n`` seeded layouts at untrained positions (>= 3 cm from every training position).

    The object is drawn in the motion's range (close for picking, distant otherwise), the
    tool in ``TOOL_RANGE`` with a small yaw. ``distractors`` (at most 2) adds further tools,
    one per row of ``DISTRACTOR_SLOTS`` on the far side of the workspace (negative y).
    """
    if len(distractors) > len(DISTRACTOR_SLOTS):
        raise ValueError(f"at most {len(DISTRACTOR_SLOTS)} distractors, got {len(distractors)}")
    objects = _object_positions(motion)
    region = CLOSE_RANGE if motion == "picking" else DISTANT_RANGE
    rng = np.random.default_rng(seed)
    out: list[Layout] = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 1000 * n:
            raise RuntimeError("could not sample valid layouts")  # pragma: no cover
        ox, oy = _sample_point(rng, region, objects)
        tx, ty = _sample_point(rng, TOOL_RANGE, TOOL_POSITIONS)
        tools = [ToolPlacement(tool, tx, ty, float(rng.uniform(*TOOL_YAW_RANGE)))]
        for name, slot in zip(distractors, DISTRACTOR_SLOTS, strict=False):
            dx, dy = float(rng.uniform(*slot.x)), float(rng.uniform(*slot.y))
            tools.append(ToolPlacement(name, dx, dy, float(rng.uniform(-0.15, 0.15))))
        lay = Layout(ox, oy, tools)
        try:
            validate_layout(lay)
        except LayoutError:
            continue
        out.append(lay)
    return out


def add_relocation(layouts: list[Layout], step: int, seed: int) -> list[Layout]:
    """Give every layout a relocate event: before control ``step`` the resting object is put
    at a seeded distant, untrained position (the paper's unexpected-situation test, after a
    drag). Modifies and returns ``layouts``."""
    rng = np.random.default_rng(seed)
    for lay in layouts:
        x, y = _sample_point(rng, DISTANT_RANGE, DISTANT_POSITIONS)
        lay.events.append(RelocateEvent(step, x, y))
        validate_layout(lay)
    return layouts


def main(argv: list[str] | None = None) -> int:
    """``dava-layouts``: write a seeded layout set to a file that ``dava-eval --layouts`` reads.

    Examples::

        dava-layouts --motion dragging --n 30 --seed 7 --out layouts/drag30.yaml
        dava-layouts --motion dragging --n 10 --tool rake --distractors squeegee --out rake.yaml
        dava-layouts --motion consecutive --n 10 --relocate-at 60 --out relocate.yaml
    """
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="dava-layouts", description=main.__doc__.split("\n")[0])
    p.add_argument("--motion", required=True, choices=MOTIONS)
    p.add_argument("--n", type=int, default=30, help="number of layouts (30)")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--tool", default=TRAINED_TOOL, help=f"tool used: {', '.join(TOOL_NAMES)}")
    p.add_argument("--distractors", nargs="*", default=[], help="extra tools on the table")
    p.add_argument("--relocate-at", type=int, default=None, metavar="STEP",
                   help="move the object back to a distant position before control step STEP "
                        "(the paper's unexpected-situation test, after a drag)")
    p.add_argument("--out", type=Path, required=True, help=".yaml, .yml or .json")
    a = p.parse_args(argv)
    try:
        if a.n < 1:
            raise ValueError(f"--n {a.n}: need at least one layout")
        for name in [a.tool, *a.distractors]:
            tool_spec_check(name)
        layouts = sample_test_layouts(a.motion, a.n, a.seed, tool=a.tool,
                                      distractors=tuple(a.distractors))
        if a.relocate_at is not None:
            add_relocation(layouts, a.relocate_at, seed=a.seed + 1)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        save_layouts(a.out, layouts, motion=a.motion)
    except ValueError as exc:  # LayoutError included
        print(f"dava-layouts: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-layouts: wrote {len(layouts)} {a.motion} layouts to {a.out}")
    return 0


def tool_spec_check(name: str) -> None:
    """Raise LayoutError naming ``name`` and the valid tools if it is unknown."""
    if name not in TOOLS:
        raise LayoutError(f"unknown tool {name!r}; valid tools: {', '.join(TOOL_NAMES)}")
