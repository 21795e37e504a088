"""The per-step attention record of closed-loop trials, and Table II from it."""

from __future__ import annotations

import numpy as np
from dava_core.analysis.attention_roles import assign_roles
from dava_core.evaluation.attention_record import (
    AFTER_RELEASE,
    BEFORE_GRASP,
    HOLDING,
    motion_types,
    record_trials,
)
from dava_core.evaluation.expert_policy import ExpertPolicy
from dava_core.evaluation.rollout import evaluate, protocol_layouts


class LooksAtTheObject:
    """Stands still; head 0 reports the object's projection, head 1 a fixed corner."""

    def bind(self, envs, motion: str) -> None:
        self.envs = envs

    def reset(self, batch_size: int) -> None:
        pass

    def step(self, image: np.ndarray, joint: np.ndarray) -> tuple[np.ndarray, dict]:
        obj = np.stack([e.project(e.privileged()["object"][None])[0] for e in self.envs])
        coords = np.stack([obj, np.tile([0.0, 0.0], (len(obj), 1))], 1)
        return joint.copy(), {"coords": coords}


def test_record_holds_coords_targets_and_segments(tmp_path) -> None:
    layouts = protocol_layouts(0, 2, ["picking"])["picking"]
    evaluate(LooksAtTheObject(), layouts, "picking", horizon=6, batch_size=2,
             record_states=tmp_path / "s.npz", progress=False)
    rec = np.load(tmp_path / "s.npz")
    assert rec["attention/coords"].shape == (2, 6, 2, 2)
    assert rec["scene/object_uv"].shape == (2, 6, 2)
    np.testing.assert_allclose(rec["attention/coords"][:, :, 0], rec["scene/object_uv"],
                               atol=1e-6)
    assert (rec["scene/segment"] == BEFORE_GRASP).all()  # standing still grasps nothing
    # Table II from the record: head 0 follows the object, head 1 nothing
    table = assign_roles(*record_trials(rec, "picking"))
    assert table.roles[0]["picking"].target == "object"
    assert table.roles[1]["picking"].target == "none"


def test_the_experts_drag_goes_through_grasp_hold_and_release(tmp_path) -> None:
    layouts = protocol_layouts(0, 1, ["dragging"])["dragging"]
    evaluate(ExpertPolicy(), layouts, "dragging", batch_size=1,
             record_states=tmp_path / "d.npz", progress=False)
    seg = np.load(tmp_path / "d.npz")["scene/segment"][0]
    first = {s: int(np.argmax(seg == s)) for s in (HOLDING, AFTER_RELEASE)}
    assert seg[0] == BEFORE_GRASP and (seg == HOLDING).any() and (seg == AFTER_RELEASE).any()
    assert 0 < first[HOLDING] < first[AFTER_RELEASE]
    types = motion_types("dragging", seg)
    assert (types[: first[AFTER_RELEASE]] == "dragging").all()
    assert (types[first[AFTER_RELEASE]:] == "picking").all()
