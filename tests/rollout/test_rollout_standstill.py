"""A policy that stands still (commands the joints it observes) never succeeds."""

from __future__ import annotations

import pytest
from dava_core.rollout import run_protocol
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
