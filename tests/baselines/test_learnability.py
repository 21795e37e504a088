"""The blob check for the two existing models: FCN Attention's keypoints must find the blob,
Vanilla FCN must read its position, so that Table I compares working models."""

import dava_baselines  # noqa: F401  (registers the baselines)
from dava_core.training.learnability import blob_check


def test_fcn_attention_keypoints_find_the_blob() -> None:
    r = blob_check("fcn_attention")
    assert r.pos_err < 0.1, f"position error {r.pos_err:.3f} (mean guess ~0.2)"  # measured 0.011
    assert r.head_dist is not None and r.head_dist < 0.08, f"closest keypoint {r.head_dist:.3f}"


def test_vanilla_fcn_reads_the_blob_position() -> None:
    r = blob_check("vanilla_fcn")
    assert r.head_dist is None  # no attention to look at
    assert r.pos_err < 0.1, f"position error {r.pos_err:.3f} (mean guess ~0.2)"  # measured 0.022
