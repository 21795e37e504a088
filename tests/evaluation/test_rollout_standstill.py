"""A policy that stands still (commands the joints it observes) never succeeds."""

from __future__ import annotations

import pytest
from dava_core.evaluation.rollout import run_protocol
from dava_sim.layouts import MOTIONS

EXPECTED_REASON = {"picking": "never_grasped", "dragging": "tool_never_grasped",
                   "consecutive": "tool_never_grasped"}


@pytest.mark.parametrize("motion", MOTIONS)
def test_stand_still_scores_zero(stand_still, motion: str) -> None:
    res = run_protocol(stand_still, seed=1000, n_trials=10, motions=[motion], progress=False)
    assert res.counts() == {motion: (0, 10)}
    assert res.metrics()[f"success/{motion}/rate"] == 0.0
    assert {r.failure_reason for r in res.records} == {EXPECTED_REASON[motion]}
    assert all(r.first_success_step is None for r in res.records)


def test_consecutive_needs_the_object_to_start_outside_the_close_range(stand_still) -> None:
    from dava_core.evaluation.rollout import evaluate
    from dava_sim.layouts import sample_test_layouts

    close = sample_test_layouts("picking", 1, seed=11)  # object already in the close range
    res = evaluate(stand_still, close, "consecutive", horizon=3, progress=False)
    assert [(r.success, r.failure_reason) for r in res.records] == [(False, "started_in_close")]


def test_opening_the_gripper_after_the_lift_is_a_drop() -> None:
    import numpy as np
    from dava_core.evaluation.expert_policy import ExpertPolicy
    from dava_core.evaluation.rollout import evaluate, protocol_layouts

    class Clumsy(ExpertPolicy):
        def step(self, image, joint):
            out, info = super().step(image, joint)
            if self._envs[0].step_index >= 46:  # lifted (lift ends ~40), returning to neutral
                out[:, 7] = np.float32(0.08)
            return out, info

    lay = protocol_layouts(1000, 1, ["picking"])["picking"]
    honest = evaluate(ExpertPolicy(), lay, "picking", progress=False).records[0]
    clumsy = evaluate(Clumsy(), lay, "picking", progress=False).records[0]
    assert honest.success and honest.first_success_step is not None
    assert not clumsy.success and clumsy.failure_reason == "dropped"
    assert clumsy.object_picked_ever and clumsy.object_pos[2] < honest.object_pos[2]
