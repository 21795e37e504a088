"""Where the gripper closed (``first_close``, ``pick_close`` in trials.csv): at the bottle and
the tool handle for the expert, far from the bottle for a policy that closes too early."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from dava_core.evaluation.expert_policy import ExpertPolicy
from dava_core.evaluation.results import CSV_COLUMNS
from dava_core.evaluation.rollout import evaluate, protocol_layouts, run_protocol

SEED = 1000


def test_the_expert_closes_on_the_handle_then_on_the_bottle(tmp_path) -> None:
    res = run_protocol(ExpertPolicy(), SEED, n_trials=4, out_dir=tmp_path, videos_per_motion=0,
                       progress=False)
    by = {m: [r for r in res.records if r.motion == m] for m in ("picking", "dragging",
                                                                  "consecutive")}
    for r in by["picking"]:
        assert r.success and r.pick_close == r.first_close and r.pick_close is not None
        assert r.pick_close.object_xy_cm < 1.0  # the planned grasp is on the bottle's axis
        assert r.pick_close.step < r.first_success_step
    for r in by["dragging"] + by["consecutive"]:
        assert r.success and r.first_close is not None and r.first_close.tool_xy_cm < 1.0
        assert r.first_close.object_xy_cm > 20.0  # the tool is fetched first, far from it
    for r in by["dragging"]:
        assert r.pick_close is None  # no pick in a drag
    for r in by["consecutive"]:  # the pick after the drag, on the bottle
        assert r.pick_close is not None and r.pick_close.step > r.first_close.step
        assert r.pick_close.object_xy_cm < 1.0
    df = pd.read_csv(tmp_path / "trials.csv")
    assert list(df.columns) == list(CSV_COLUMNS)
    drag = df[df.motion == "dragging"]
    assert drag.pick_close_step.isna().all() and drag.first_close_tool_xy_cm.lt(1.0).all()


def test_closing_at_the_start_is_placed_far_from_the_bottle() -> None:
    class Grabby(ExpertPolicy):
        """The expert, but the gripper is commanded shut from step 3 on."""

        def step(self, image, joint):
            out, info = super().step(image, joint)
            if self._envs[0].step_index >= 3:
                out[:, 7] = np.float32(0.0)
            return out, info

    lay = protocol_layouts(SEED, 2, ["picking"])["picking"]
    for r in evaluate(Grabby(), lay, "picking", progress=False).records:
        assert not r.success
        assert r.first_close is not None and r.first_close.step == 3
        assert r.pick_close == r.first_close
        assert r.first_close.object_xy_cm > 10.0 and r.first_close.object_dz_cm > 10.0
        assert math.isfinite(r.first_close.tool_xy_cm)  # the tool lies on the table here too
