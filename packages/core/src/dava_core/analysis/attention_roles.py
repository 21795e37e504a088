"""Which head follows which target in which kind of motion: the paper's Table II, computed.

The paper reads Table II off its heatmaps: per head, the target it tracks while the robot is
neutral or picking and the one it tracks while dragging (head 0 tool/tool, head 1 gripper/tool,
head 2 object/object, head 3 gripper/object). A head that tracks the same thing in both is
*appearance-based*; one that switches target while keeping a function (the end effector, the
support) is *role-based*.

Here the targets are the simulator's projections (``privileged/*_uv``): the gripper tip, the
object, and the tool (the nearer of its blade and handle). Per head and motion type the
assigned target is the one with the smallest median image distance over the steps of that
type, with that distance and the share of steps within ``radius`` as the evidence, and
``none`` when no target's median is within ``radius``. Head numbers are the model's own; a
trained model has no reason to order its heads as the paper's did, so the comparison is by
pattern (how many role-based heads, which targets are covered), not by index.

Motion type of a demonstration step (from the dataset's phases): a picking episode is
"picking" throughout, a dragging episode "dragging"; a consecutive episode is "dragging" until
the robot is back at the neutral pose after releasing the tool, "picking" after.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from dava_sim.dataset import Episode

MOTION_TYPES = ("picking", "dragging")  # Table II's columns: neutral/picking, dragging
ROLE_TARGETS: dict[str, tuple[str, ...]] = {
    "gripper": ("gripper_tip",),
    "object": ("object",),
    "tool": ("tool_blade", "tool_handle"),
}
# Hiruma et al., Table II: head -> (neutral/picking target, dragging target)
PAPER_ROLES: dict[int, tuple[str, str]] = {0: ("tool", "tool"), 1: ("gripper", "tool"),
                                           2: ("object", "object"), 3: ("gripper", "object")}
NONE = "none"


def demo_motion_types(ep: Episode, phase_names: Sequence[str]) -> np.ndarray:
    """``(T,)`` array of "picking" / "dragging" for the steps of a demonstration."""
    t = ep.length
    if ep.motion == "picking":
        return np.full(t, "picking", dtype=object)
    if ep.motion == "dragging":
        return np.full(t, "dragging", dtype=object)
    if ep.motion != "consecutive":
        raise ValueError(f"episode {ep.name!r}: unknown motion {ep.motion!r}")
    names = [phase_names[int(p)] for p in ep.phase]
    if "release" not in names:
        raise ValueError(f"episode {ep.name!r}: a consecutive demonstration without a 'release' "
                         "phase; re-collect the dataset with `dava-collect`")
    after = names.index("release")
    # the drag segment ends when the arm is back at neutral after releasing the tool
    end = next((i for i in range(after, t) if names[i] == "neutral"), t)
    out = np.full(t, "picking", dtype=object)
    out[:end] = "dragging"
    return out


@dataclass(frozen=True)
class HeadRole:
    """One head in one motion type."""

    target: str  # a ROLE_TARGETS key or "none"
    median_distance: float  # to the assigned (or nearest) target, image units
    share_within: float  # of the steps within radius of that target
    steps: int


@dataclass(frozen=True)
class RoleTable:
    """``roles[head][motion_type]`` and the radius used."""

    roles: list[dict[str, HeadRole]]
    radius: float

    def kind(self, head: int) -> str:
        """appearance-based (same target in both), role-based (different), or "-"."""
        a, b = (self.roles[head][m].target for m in MOTION_TYPES)
        if NONE in (a, b):
            return "-"
        return "appearance" if a == b else "role"

    def role_based(self) -> int:
        return sum(self.kind(h) == "role" for h in range(len(self.roles)))

    def frame(self, model: str = "", source: str = "") -> pd.DataFrame:
        """Table II's layout: one row per head, the paper's assignment beside."""
        rows = []
        for h, per in enumerate(self.roles):
            paper = PAPER_ROLES.get(h, (NONE, NONE))
            row = {"model": model, "source": source, "head": h}
            for m, p in zip(MOTION_TYPES, paper, strict=True):
                r = per[m]
                row[f"{m}"] = r.target
                row[f"{m}_median_dist"] = round(r.median_distance, 3)
                row[f"{m}_share_within"] = round(r.share_within, 2)
                row[f"paper_{m}"] = p
            row["kind"] = self.kind(h)
            row["paper_kind"] = "appearance" if paper[0] == paper[1] else "role"
            rows.append(row)
        return pd.DataFrame(rows)


def _role_distances(coords: np.ndarray, ep: Episode) -> np.ndarray:
    """``(T, N, R)`` image distance of each head to each role target (tool: nearer part)."""
    out = []
    for role, parts in ROLE_TARGETS.items():
        missing = [p for p in parts if f"{p}_uv" not in ep.privileged]
        if missing:
            raise ValueError(f"episode {ep.name!r} has no privileged {missing} projections "
                             f"(role {role!r}); re-collect the dataset with `dava-collect`")
        d = np.stack([np.linalg.norm(coords - ep.privileged[f"{p}_uv"][:, None, :], axis=-1)
                      for p in parts], -1).min(-1)  # (T, N)
        out.append(d)
    return np.stack(out, -1)


def assign_roles(coords: Sequence[np.ndarray], episodes: Sequence[Episode],
                 motion_types: Sequence[np.ndarray], radius: float = 0.1) -> RoleTable:
    """Per head and motion type, the target it tracks (see the module docstring).

    coords[e] ``(T, N, 2)`` in [0, 1]; motion_types[e] ``(T,)`` of "picking"/"dragging".
    """
    if not (len(coords) == len(episodes) == len(motion_types)) or not episodes:
        raise ValueError(f"need one coordinate array and one motion-type array per episode, got "
                         f"{len(coords)} / {len(motion_types)} for {len(episodes)} episodes")
    dist = np.concatenate([_role_distances(c, ep) for c, ep in zip(coords, episodes,
                                                                   strict=True)], 0)
    kind = np.concatenate([np.asarray(m) for m in motion_types], 0)
    if len(kind) != len(dist):
        raise ValueError("motion_types must have one entry per step of each episode")
    names = list(ROLE_TARGETS)
    roles: list[dict[str, HeadRole]] = []
    for h in range(dist.shape[1]):
        per: dict[str, HeadRole] = {}
        for m in MOTION_TYPES:
            d = dist[kind == m, h]  # (steps, R)
            if len(d) == 0:
                per[m] = HeadRole(NONE, float("nan"), 0.0, 0)
                continue
            med = np.median(d, 0)
            k = int(np.argmin(med))
            target = names[k] if med[k] <= radius else NONE
            per[m] = HeadRole(target, float(med[k]), float((d[:, k] <= radius).mean()), len(d))
        roles.append(per)
    return RoleTable(roles, float(radius))
