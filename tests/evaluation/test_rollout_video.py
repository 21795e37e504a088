"""Rollout videos: attention points in each head's colour, outcome on the last frame."""

from __future__ import annotations

import imageio.v2 as iio
import numpy as np
import pytest
from dava_core.evaluation.rollout import evaluate, protocol_layouts
from dava_core.evaluation.rollout_video import HEAD_COLOURS, outcome_banner, overlay_points


def test_overlay_draws_each_head_in_its_colour() -> None:
    frame = np.full((64, 64, 3), 128, np.uint8)
    coords = np.array([[0.25, 0.25], [0.75, 0.75]])
    out = overlay_points(frame, coords, radius=6)
    assert out.shape == frame.shape and out.dtype == np.uint8
    for (x, y), colour in zip(coords, HEAD_COLOURS, strict=False):
        cx, cy = int(round(x * 63)), int(round(y * 63))
        ring = out[cy - 7:cy + 8, cx - 7:cx + 8].reshape(-1, 3)
        assert (np.abs(ring.astype(int) - colour).sum(1) < 30).any()
    np.testing.assert_array_equal(overlay_points(frame, None), frame)


def test_banner_differs_for_success_and_failure() -> None:
    frame = np.zeros((128, 128, 3), np.uint8)
    ok, bad = outcome_banner(frame, True, None), outcome_banner(frame, False, "dropped")
    assert ok[-20:].any() and bad[-20:].any() and not np.array_equal(ok, bad)
    assert ok[-20:, :, 1].max() > ok[-20:, :, 0].max()  # green text
    assert bad[-20:, :, 0].max() > bad[-20:, :, 1].max()  # red text


def test_video_has_horizon_plus_one_frames(reactive, tmp_path) -> None:
    layouts = protocol_layouts(5, 3, ["picking"])["picking"]
    res = evaluate(reactive, layouts, "picking", horizon=7, video_dir=tmp_path,
                   videos_per_motion=2, progress=False, video_size=128)
    assert [p.name for p in res.videos] == ["picking_trial000.mp4", "picking_trial001.mp4"]
    assert [r.video is not None for r in res.records] == [True, True, False]
    frames = [f for f in iio.get_reader(res.videos[0])]
    assert len(frames) == 8 and frames[0].shape == (128, 128, 3)


@pytest.mark.slow
def test_dava_eval_writes_a_video_without_mujoco_gl_set(tmp_path) -> None:
    """From a plain shell (no MUJOCO_GL) dava-eval renders headless instead of dying in GLFW."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.pop("DISPLAY", None)
    out = tmp_path / "eval"
    proc = subprocess.run(
        [sys.executable, "-m", "dava_core.experiments.evaluate_cli", "--expert",
         "--motions", "picking",
         "--trials", "1", "--batch-size", "1", "--videos", "1", "--horizon", "8",
         "--out", str(out), "--quiet"], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "videos" / "picking_trial000.mp4").stat().st_size > 0


def test_heatmap_tints_where_each_head_looks_in_its_colour() -> None:
    from dava_core.evaluation.rollout_video import overlay_heatmaps

    frame = np.full((64, 64, 3), 100, np.uint8)
    maps = np.zeros((2, 8, 8), np.float32)
    maps[0, 1, 1] = 1.0  # head 0: top-left cell
    maps[1, 6, 6] = 1.0  # head 1: bottom-right cell
    out = overlay_heatmaps(frame, maps).astype(int)
    for head, (r, c) in enumerate([(12, 12), (52, 52)]):
        tint = out[r, c] - 100
        colour = np.asarray(HEAD_COLOURS[head]) - 100
        assert np.sign(tint).tolist() == np.sign(colour).tolist(), (head, tint)
    assert (out[32, 0] == 100).all()  # nowhere near a peak: untouched
    np.testing.assert_array_equal(overlay_heatmaps(frame, None), frame)
    # the points are drawn on top, with each head's number
    pts = overlay_points(frame, np.array([[0.2, 0.2], [0.8, 0.8]]), heatmaps=maps)
    assert pts.shape == frame.shape and not np.array_equal(pts, overlay_heatmaps(frame, maps))
