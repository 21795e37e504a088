"""What an evaluation returns: one :class:`TrialRecord` per trial, gathered in an
:class:`EvalResult` (counts, the logged metric names, the CSV the runs keep)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from dava_sim.layouts import MOTIONS

from dava_core.evaluation.rollout_outcome import GripperClose

FAILURE_PREFIX = "failure"
CLOSE_FIELDS = tuple(f.name for f in fields(GripperClose))  # step, then distances [cm]


@dataclass
class TrialRecord:
    """One trial. ``trial``: index within its motion's evaluation; ``layout_index``: index into
    the layouts given; ``steps``: control steps run; ``first_success_step``: first frame at which
    the success condition held (None: never); ``object_pos`` (3,) [m] and ``object_quat``
    (4,) (w,x,y,z) at the end; ``failure_reason``, ``first_close`` and ``pick_close`` (where
    the gripper closed first, and first in the pick): see
    :mod:`dava_core.evaluation.rollout_outcome`."""

    motion: str
    trial: int
    layout_index: int
    layout: dict[str, Any]
    success: bool
    steps: int
    first_success_step: int | None
    failure_reason: str | None
    object_pos: tuple[float, float, float]
    object_quat: tuple[float, float, float, float]
    object_grasped_ever: bool
    object_picked_ever: bool
    tool_grasped_ever: bool
    tool_held_at_end: bool
    reached_close_ever: bool
    events: list[dict[str, Any]] = field(default_factory=list)
    mujoco_warnings: dict[str, int] = field(default_factory=dict)
    video: str | None = None
    first_close: GripperClose | None = None
    pick_close: GripperClose | None = None

    def row(self) -> dict[str, Any]:
        """Flat CSV row: object pose split into columns, layout/events/warnings as JSON."""
        x, y, z = self.object_pos
        qw, qx, qy, qz = self.object_quat
        return {
            "motion": self.motion, "trial": self.trial, "layout_index": self.layout_index,
            "success": self.success, "steps": self.steps,
            "first_success_step": self.first_success_step,
            "failure_reason": self.failure_reason,
            "object_x": x, "object_y": y, "object_z": z,
            "object_qw": qw, "object_qx": qx, "object_qy": qy, "object_qz": qz,
            "object_grasped_ever": self.object_grasped_ever,
            "object_picked_ever": self.object_picked_ever,
            "tool_grasped_ever": self.tool_grasped_ever,
            "tool_held_at_end": self.tool_held_at_end,
            "reached_close_ever": self.reached_close_ever,
            "layout": json.dumps(self.layout, sort_keys=True),
            "events": json.dumps(self.events),
            "mujoco_warnings": json.dumps(self.mujoco_warnings, sort_keys=True),
            "video": self.video,
            **_close_columns("first_close", self.first_close),
            **_close_columns("pick_close", self.pick_close),
        }


def _close_columns(prefix: str, close: GripperClose | None) -> dict[str, Any]:
    """``<prefix>_<field>`` for each field of :class:`GripperClose` (None: no close); the
    distances rounded to 0.1 mm, the step as it is."""
    if close is None:
        return {f"{prefix}_{k}": None for k in CLOSE_FIELDS}
    values = {k: getattr(close, k) for k in CLOSE_FIELDS}
    return {f"{prefix}_{k}": v if isinstance(v, int) else round(v, 2) for k, v in values.items()}


CSV_COLUMNS: tuple[str, ...] = (
    "motion", "trial", "layout_index", "success", "steps", "first_success_step",
    "failure_reason", "object_x", "object_y", "object_z", "object_qw", "object_qx", "object_qy",
    "object_qz", "object_grasped_ever", "object_picked_ever", "tool_grasped_ever",
    "tool_held_at_end", "reached_close_ever", "layout", "events", "mujoco_warnings", "video",
    *(f"{p}_{k}" for p in ("first_close", "pick_close") for k in CLOSE_FIELDS),
)


@dataclass
class EvalResult:
    """Per-trial records of one or more motions, plus where videos/states went and timings.

    ``timing``: per control step of every batch, seconds spent in ``policy`` (the batched
    ``step`` call), ``physics`` (all envs' ``step``), ``render`` (the model images) and
    ``video`` (larger renders + overlays), and the ``batch`` size of that step.
    """

    records: list[TrialRecord]
    horizons: dict[str, int]
    videos: list[Path] = field(default_factory=list)
    states: dict[str, Path] = field(default_factory=dict)
    timing: dict[str, np.ndarray] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def motions(self) -> list[str]:
        """Motions present, in protocol order."""
        present = {r.motion for r in self.records} | set(self.horizons)
        return [m for m in MOTIONS if m in present]

    def counts(self) -> dict[str, tuple[int, int]]:
        """``{motion: (successes, trials)}``."""
        return {m: (sum(r.success for r in self.records if r.motion == m),
                    sum(r.motion == m for r in self.records)) for m in self.motions}

    def metrics(self) -> dict[str, float]:
        """``success/<motion>/{count,trials,rate}`` (the names tracking logs)."""
        out: dict[str, float] = {}
        for m, (k, n) in self.counts().items():
            out[f"success/{m}/count"] = float(k)
            out[f"success/{m}/trials"] = float(n)
            out[f"success/{m}/rate"] = k / n if n else math.nan
        return out

    def failure_metrics(self) -> dict[str, float]:
        """``failure/<motion>/<reason>``: how many trials failed for each reason (only the
        reasons that occurred; see :mod:`dava_core.evaluation.rollout_outcome`)."""
        out: dict[str, float] = {}
        for r in self.records:
            if not r.success:
                key = f"{FAILURE_PREFIX}/{r.motion}/{r.failure_reason or 'other'}"
                out[key] = out.get(key, 0.0) + 1.0
        return out

    def to_dataframe(self) -> pd.DataFrame:
        """One row per trial (see :meth:`TrialRecord.row`)."""
        return pd.DataFrame([r.row() for r in self.records], columns=list(CSV_COLUMNS))

    def write_csv(self, path: str | Path) -> Path:
        """Write :meth:`to_dataframe` as CSV; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.to_dataframe().to_csv(path, index=False)
        return path

    def summary(self) -> str:
        """``picking 29/30  dragging 30/30 ...``."""
        return "  ".join(f"{m} {k}/{n}" for m, (k, n) in self.counts().items())

    @classmethod
    def concat(cls, results: Iterable[EvalResult]) -> EvalResult:
        """Merge results of different motions (records, videos, states, timings)."""
        results = list(results)
        timing: dict[str, np.ndarray] = {}
        for key in {k for r in results for k in r.timing}:
            timing[key] = np.concatenate([r.timing[key] for r in results if key in r.timing])
        return cls(records=[rec for r in results for rec in r.records],
                   horizons={m: h for r in results for m, h in r.horizons.items()},
                   videos=[v for r in results for v in r.videos],
                   states={m: p for r in results for m, p in r.states.items()},
                   timing=timing, wall_s=sum(r.wall_s for r in results))


# ---------------------------------------------------------------------------------- checks
