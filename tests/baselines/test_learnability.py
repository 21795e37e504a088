"""The blob check for the two existing models: FCN Attention's keypoints must find the blob,
Vanilla FCN must read its position, so that Table I compares working models."""

import dava_baselines  # noqa: F401  (registers the baselines)
import pytest
from dava_core.training.learnability import blob_check, task_frame_check

# Minutes of training or many processes: the full tier (make test-full), not make test.
pytestmark = pytest.mark.slow


def test_fcn_attention_keypoints_find_the_blob() -> None:
    r = blob_check("fcn_attention")
    assert r.pos_err < 0.1, f"position error {r.pos_err:.3f} (mean guess ~0.2)"  # measured 0.011
    assert r.head_dist is not None and r.head_dist < 0.08, f"closest keypoint {r.head_dist:.3f}"


def test_vanilla_fcn_reads_the_blob_position() -> None:
    r = blob_check("vanilla_fcn")
    assert r.head_dist is None  # no attention to look at
    assert r.pos_err < 0.1, f"position error {r.pos_err:.3f} (mean guess ~0.2)"  # measured 0.022


# The task's own frames (task_frame_check; measured at 200 steps, held-out error against the
# mean guess 0.089): raw frames FCN Attention 0.087 (closest keypoint 0.45), Vanilla FCN 0.086;
# centred on the mean training frame x 4 (the recipe's data.frame_gain) 0.017 (0.05) and 0.016.
def test_on_raw_task_frames_vanilla_fcn_stays_at_the_mean_guess() -> None:
    """Why the recipe centres the frames: without it the bottle's position is not read at all
    (FCN Attention likewise, 0.087: benchmarks/bench_learnability.py --task)."""
    r = task_frame_check("vanilla_fcn", frame_gain=0.0)
    assert r.pos_err > 0.8 * r.mean_guess, f"error {r.pos_err:.3f}, guess {r.mean_guess:.3f}"


def test_centred_task_frames_let_fcn_attention_find_the_bottle() -> None:
    r = task_frame_check("fcn_attention", frame_gain=4.0)
    assert r.pos_err < 0.5 * r.mean_guess, f"error {r.pos_err:.3f}, guess {r.mean_guess:.3f}"
    assert r.head_dist is not None and r.head_dist < 0.1, f"closest keypoint {r.head_dist:.3f}"


def test_centred_task_frames_let_vanilla_fcn_read_the_bottle() -> None:
    r = task_frame_check("vanilla_fcn", frame_gain=4.0)
    assert r.pos_err < 0.5 * r.mean_guess, f"error {r.pos_err:.3f}, guess {r.mean_guess:.3f}"
