"""The blob check (dava_core.training.learnability): every attention variant must find one bright
4x4-pixel blob on a 64x64 frame and read its position, in seconds. With the paper's printed
sqrt(HW) temperature and zero-bias queries the model does not (measured: position error 0.19,
the mean guess is ~0.2; closest head 0.26 away): the check tells the two apart."""

import dava_core.models.family  # noqa: F401  (registers the variants)
import pytest
import torch
from dava_core.training.learnability import blob_batch, blob_check, task_frame_check


# The proposed model's check stays in the fast tier (make test): the ability the task needs.
@pytest.mark.parametrize("variant", ["active_layered",
                                     *(pytest.param(v, marks=pytest.mark.slow) for v in
                                       ("passive_layered", "active_single", "passive_single"))])
def test_attention_finds_the_blob(variant: str) -> None:
    r = blob_check(variant)
    # measured 0.006 (single) to 0.07 (passive layered, which reads coordinates 2 steps late)
    assert r.pos_err < 0.1, f"{variant}: position error {r.pos_err:.3f} (mean guess ~0.2)"
    # one 8x8 attention cell is 0.125 wide; measured 0.04 for every variant
    assert r.head_dist is not None and r.head_dist < 0.08, \
        f"{variant}: closest head {r.head_dist:.3f} from the blob"
    assert r.heads_spread is not None and r.heads_spread > 0.1, "heads identical"


@pytest.mark.slow
def test_the_printed_temperature_and_dead_queries_do_not_find_it() -> None:
    """The recipe the paper leaves open matters: the first build's settings fail the check."""
    r = blob_check("active_layered",
                   model={"attention_temperature": None, "query_init_std": 0.0})
    assert r.pos_err > 0.15 and r.head_dist is not None and r.head_dist > 0.15


def test_blob_batch_target_is_the_blob_centre() -> None:
    b = blob_batch(torch.Generator().manual_seed(0), batch=4, t=2, size=64, blob=4)
    img = b["image"][:, 0, 0]  # red channel (B, H, W)
    for i in range(4):
        rows, cols = torch.nonzero(img[i] > 0.8, as_tuple=True)
        centre = torch.stack([cols.float().mean() + 0.5, rows.float().mean() + 0.5]) / 64
        assert torch.allclose(centre, b["target"][i, 0], atol=1e-4)



# The task's own frames (dava_core.training.learnability.task_frame_check): a bottle of a few
# low-contrast pixels on the tan table, the arm in view, 72 distinct training frames. Measured
# at 200 steps (held-out error / mean guess 0.089; closest head): on raw frames 0.047 (head
# 0.16), with the frames centred on the mean training frame x 4 (the recipe's data.frame_gain)
# 0.027 (head 0.07). The baselines: tests/baselines/test_learnability.py.
RECIPE = {"query_norm": 3.16, "value_activation": "tanh"}  # recipe/shared/attention_family.yaml
NO_ATT_TERMS = {"alpha_feat": 0.0, "alpha_coord": 0.0}


@pytest.mark.slow
def test_centred_frames_let_active_layered_read_the_bottle() -> None:
    r = task_frame_check("active_layered", frame_gain=4.0, model=RECIPE, loss=NO_ATT_TERMS)
    assert r.pos_err < 0.5 * r.mean_guess, f"error {r.pos_err:.3f}, guess {r.mean_guess:.3f}"
    assert r.head_dist is not None and r.head_dist < 0.1, f"closest head {r.head_dist:.3f}"
