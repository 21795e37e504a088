"""The pick-after-drag diagnosis: the scenes it restarts, its inputs, and its command."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from dava_core.analysis.pick_after_drag import (
    PICK_START,
    DragTrial,
    PickAfterDrag,
    run_consecutive,
    scene_layouts,
)
from dava_core.experiments import pick_after_drag_cli as cli
from dava_sim.layouts import HANDLE_WORKSPACE, sample_test_layouts


def _trial(i: int, dragged: bool = True, held: bool = False, obj=(0.45, 0.01),
           tool=(0.42, 0.15)) -> DragTrial:
    return DragTrial(i, False, "never_grasped", dragged, held, obj, tool, 0.05, 4.0, 6.0)


def test_scene_layouts_restart_only_finished_drags_and_say_why_not() -> None:
    trials = [_trial(0), _trial(1, dragged=False), _trial(2, held=True),
              _trial(3, obj=(0.45, 0.01), tool=(0.45, 0.01)),  # the tool lies on the bottle
              _trial(4, tool=(HANDLE_WORKSPACE.x[0] - 0.004, 0.15))]  # just behind the edge
    lays, idx, skipped = scene_layouts(trials)
    assert idx == [0, 4]
    assert set(skipped) == {1, 2, 3}
    assert "close range" in skipped[1] and "held" in skipped[2] and "overlaps" in skipped[3]
    assert (lays[0].object_x, lays[0].object_y) == (0.45, 0.01)
    tool = lays[0].tools[0]
    assert (tool.x, tool.y, tool.yaw) == (0.42, 0.15, 0.05)
    # a tool pushed behind the workspace's edge is put just inside it, nowhere else moved
    assert HANDLE_WORKSPACE.x[0] < lays[1].tools[0].x < HANDLE_WORKSPACE.x[0] + 0.002
    assert lays[1].tools[0].y == 0.15


def test_in_loop_follows_the_restarted_trials() -> None:
    trials = [DragTrial(i, i % 2 == 0, None, True, False, (0.45, 0.0), (0.42, 0.15), 0.0,
                        None, None) for i in range(4)]
    res = PickAfterDrag(trials, scene_indices=[3, 0], fresh=[True, False],
                        picking_success=(1, 2))
    assert res.in_loop() == [False, True]
    s = res.summary()
    assert (s["consecutive_success"], s["scenes"], s["in_loop_success"], s["fresh_success"]) \
        == (2, 2, 1, 1)


def test_run_consecutive_reads_the_scene_at_the_pick_start(stand_still) -> None:
    lays = sample_test_layouts("consecutive", 2, seed=5)
    with pytest.raises(ValueError, match="horizon"):
        run_consecutive(stand_still, lays, horizon=PICK_START)
    trials = run_consecutive(stand_still, lays, horizon=PICK_START + 2, progress=False)
    assert [t.index for t in trials] == [0, 1]
    for t, lay in zip(trials, lays, strict=True):
        # an arm that stands still drags nothing: the scene is the layout's own
        assert not t.success and not t.dragged and not t.tool_held
        assert np.allclose(t.object_xy, (lay.object_x, lay.object_y), atol=2e-3)
        assert np.allclose(t.tool_xy, (lay.tools[0].x, lay.tools[0].y), atol=2e-3)
        assert t.failure_reason == "tool_never_grasped"
        assert t.close_xy_cm is None


def test_cli_refuses_bad_input_before_any_trial(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert cli.main(["--checkpoint", str(tmp_path / "none.ckpt"), "--data",
                     str(tmp_path / "missing.h5"), "--out", str(out)]) == 2
    assert "missing.h5: no such dataset file" in capsys.readouterr().err
    assert cli.main(["--checkpoint", str(tmp_path / "none.ckpt"), "--data",
                     str(tmp_path / "missing.h5"), "--trials", "0", "--out", str(out)]) == 2
    assert "--trials must be >= 1" in capsys.readouterr().err
    assert not out.exists()  # nothing half-written


def test_cli_writes_the_trials_and_the_summary(tiny_checkpoint: Path, tmp_path: Path) -> None:
    # the fixture writes <tmp>/demo.h5 and trains into <tmp>/run/...
    data = next(p / "demo.h5" for p in tiny_checkpoint.parents if (p / "demo.h5").is_file())
    out = tmp_path / "pad"
    assert cli.main(["--checkpoint", str(tiny_checkpoint), "--data", str(data), "--trials",
                     "2", "--out", str(out), "--quiet"]) == 0
    frame = pd.read_csv(out / "trials.csv")
    assert list(frame["trial"]) == [0, 1]
    assert {"success", "dragged_by_pick_start", "fresh_pick", "skipped"} <= set(frame.columns)
    # a trial is either restarted as a fresh pick or says why it was not
    assert (frame["fresh_pick"].notna() ^ frame["skipped"].notna()).all()
    page = (out / "summary.md").read_text()
    assert "a fresh pick (reset state)" in page and "Consecutive in the loop: " in page
    assert "Measured with the code of commit" in page  # a committed summary names its code
