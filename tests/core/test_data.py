"""DemoDataModule: padding + mask, normalisation from the training split, augmentation, errors."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import torch
from dava_core.data.datamodule import (
    PICK_HALF_START,
    AugmentConfig,
    Collate,
    DemoDataModule,
    LengthBucketSampler,
    augment_batch,
    hold_images,
    later_anchors,
    pick_after_drag_halves,
)
from dava_core.data.normalize import Normalizer
from dava_sim.dataset import DatasetError, read_dataset
from torch import Tensor


def test_batches_pad_to_longest_with_mask(make_dataset) -> None:
    dm = DemoDataModule(make_dataset(lengths=(12, 8, 10)), batch_size=3, shuffle=False)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["image"].shape == (3, 12, 3, 16, 16) and batch["image"].dtype == torch.float32
    assert 0.0 <= batch["image"].min() and batch["image"].max() <= 1.0
    assert batch["joint"].shape == (3, 12, 8)
    assert batch["length"].tolist() == [12, 8, 10]
    assert batch["mask"].sum(1).tolist() == [12, 8, 10]
    assert not batch["mask"][1, 8:].any() and batch["mask"][1, :8].all()
    assert torch.equal(batch["joint"], batch["joint_in"])  # augmentation off by default
    assert batch["neutral"][0, 0] and not batch["neutral"][1, 9]  # padding is never neutral
    assert dm.neutral_index == 0 and dm.joint_dim == 8 and dm.image_size == (16, 16)


def test_length_buckets_hold_one_length_and_cover_every_episode_once() -> None:
    lengths = [60, 120, 60, 60, 120, 60, 60, 120, 60, 60, 60]
    torch.manual_seed(0)
    sampler = LengthBucketSampler(lengths, batch_size=3)
    epochs = [list(sampler) for _ in range(2)]
    for batches in epochs:
        assert len(batches) == len(sampler) == 3 + 1  # 8 of 60 -> 3 batches, 3 of 120 -> 1
        assert sorted(i for b in batches for i in b) == list(range(len(lengths)))
        assert all(len({lengths[i] for i in b}) == 1 for b in batches)
    assert epochs[0] != epochs[1]  # reshuffled every epoch
    torch.manual_seed(0)
    assert list(LengthBucketSampler(lengths, batch_size=3)) == epochs[0]  # seeded


def test_bucketed_loader_pads_nothing(make_dataset) -> None:
    dm = DemoDataModule(make_dataset(lengths=(12, 8, 12, 8)), batch_size=2,
                        bucket_by_length=True)
    dm.setup("fit")
    for batch in dm.train_dataloader():
        assert batch["mask"].all()  # equal lengths: no padded step
        assert batch["target"].shape == batch["joint"].shape


def test_normalizer_covers_joints_and_commands(make_dataset) -> None:
    dm = DemoDataModule(make_dataset(), joint_range=(0.1, 0.9))
    dm.setup()
    both = np.concatenate([it[k].numpy() for it in dm.train_set.items
                           for k in ("joint", "target")])
    np.testing.assert_allclose(both.min(0), 0.1, atol=1e-6)
    np.testing.assert_allclose(both.max(0), 0.9, atol=1e-6)


def test_normalizer_fits_train_split_and_inverts(make_dataset) -> None:
    dm = DemoDataModule(make_dataset(), joint_range=(0.1, 0.9))
    dm.setup()
    joints = np.concatenate([it["joint"].numpy() for it in dm.train_set.items])
    np.testing.assert_allclose(joints.min(0), 0.1, atol=1e-6)
    np.testing.assert_allclose(joints.max(0), 0.9, atol=1e-6)
    raw = np.random.default_rng(0).normal(size=(50, 8)).astype(np.float32)
    norm = dm.normalizer
    back = norm.denormalize_joint_np(norm.normalize_joint_np(raw))
    np.testing.assert_allclose(back, raw, rtol=0, atol=1e-9)
    t = torch.from_numpy(raw)
    torch.testing.assert_close(norm.denormalize_joint(norm.normalize_joint(t)), t,
                               rtol=0, atol=1e-5)
    again = Normalizer.from_dict(norm.to_dict())  # plain-list round trip is exact
    assert torch.equal(again.joint_min, norm.joint_min) and again.lo == norm.lo


def test_constant_joint_does_not_divide_by_zero() -> None:
    joints = np.zeros((5, 2), np.float32)
    joints[:, 1] = np.arange(5)
    norm = Normalizer.fit(joints)
    out = norm.normalize_joint_np(joints)
    assert np.isfinite(out).all() and np.allclose(out[:, 0], 0.1)
    np.testing.assert_allclose(norm.denormalize_joint_np(out), joints, atol=1e-9)


def test_augmentation_changes_inputs_not_targets(make_dataset) -> None:
    dm = DemoDataModule(make_dataset(), augment={"brightness": 0.1, "contrast": 0.1,
                                                 "image_noise": 0.02, "joint_noise": 0.01})
    dm.setup()
    clean = DemoDataModule(make_dataset(name="b.h5"), shuffle=False)
    clean.setup()
    batch = next(iter(clean.train_dataloader()))
    aug = augment_batch(batch, dm.augment, torch.Generator().manual_seed(0))
    assert not torch.equal(aug["image"], batch["image"])
    assert 0 <= aug["image"].min() and aug["image"].max() <= 1
    assert torch.equal(aug["joint"], batch["joint"])
    assert not torch.equal(aug["joint_in"], batch["joint"])
    assert not AugmentConfig().enabled
    assert torch.equal(aug["target"], batch["target"])  # labels are never augmented


def test_joint_dropout_holds_whole_sequences_at_their_first_frame(make_dataset) -> None:
    dm = DemoDataModule(make_dataset(lengths=(12, 8, 10, 9)), batch_size=4, shuffle=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    out = augment_batch(batch, AugmentConfig(joint_dropout=0.5),
                        torch.Generator().manual_seed(1))  # this seed drops rows 1 and 2
    held = [bool((out["joint_in"][i] == batch["joint"][i, :1]).all()) for i in range(4)]
    kept = [bool(torch.equal(out["joint_in"][i], batch["joint"][i])) for i in range(4)]
    assert all(h != k for h, k in zip(held, kept, strict=True))  # each row: one or the other
    assert any(held) and any(kept)
    assert torch.equal(out["target"], batch["target"])
    always = augment_batch(batch, AugmentConfig(joint_dropout=1.0))
    assert torch.equal(always["joint_in"], batch["joint"][:, :1].expand_as(batch["joint"]))


def leading_run(x: Tensor, frame: Tensor) -> int:
    """How many leading steps of ``x`` (T, ...) equal ``frame`` (...)."""
    same = (x == frame).flatten(1).all(-1)  # (T,)
    return int(same.long().cumprod(0).sum())


def test_joint_hold_steps_holds_only_a_prefix(make_dataset) -> None:
    """With joint_hold_steps=k a dropped sequence is held for its first 1..k steps, then its
    demonstrated joints return; the targets never change."""
    dm = DemoDataModule(make_dataset(lengths=(12, 12, 12, 12)), batch_size=4, shuffle=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    k = 4
    spans = set()
    for seed in range(8):
        out = augment_batch(batch, AugmentConfig(joint_dropout=1.0, joint_hold_steps=k),
                            torch.Generator().manual_seed(seed))
        assert torch.equal(out["target"], batch["target"])
        for i in range(4):
            span = leading_run(out["joint_in"][i], batch["joint"][i, 0])
            assert 1 <= span <= k
            torch.testing.assert_close(out["joint_in"][i, span:], batch["joint"][i, span:])
            spans.add(span)
    assert len(spans) > 1  # the prefix length is drawn, not fixed


def test_collate_augments_bytes_as_the_float_batch_would(make_dataset) -> None:
    """Collate moves frames (tail and image hold) as uint8 and jitters in place: the batch is
    bit for bit ``augment_batch`` of the clean float batch with the same random draws, and
    ``augment_batch`` leaves the batch it is given untouched."""
    dm = DemoDataModule(make_dataset(lengths=(12, 12, 10)), batch_size=3, shuffle=False)
    dm.setup()
    items = [dm.train_set[i] for i in range(3)]
    cfg = AugmentConfig(brightness=0.05, contrast=0.1, image_noise=0.01, joint_noise=0.01,
                        joint_dropout=0.5, image_hold=0.5, image_hold_steps=4,
                        image_hold_at="stages", tail_hold_steps=3)
    clean = Collate(None)(items)
    before = {k: v.clone() for k, v in clean.items()}
    torch.manual_seed(7)
    reference = augment_batch(clean, cfg)  # float frames in
    torch.manual_seed(7)
    collated = Collate(cfg)(items)  # uint8 frames in
    assert clean["image"].dtype == collated["image"].dtype == torch.float32
    assert reference.keys() == collated.keys()
    assert all(torch.equal(reference[k], collated[k]) for k in reference)
    assert all(torch.equal(before[k], clean[k]) for k in before)
    assert collated["image"].shape[1] == 12 + 3


def test_image_hold_holds_the_first_frame_over_a_prefix(make_dataset) -> None:
    """With image_hold=1, image_hold_steps=k every sequence shows its first frame over its
    first 1..k steps, then its own frames; joints and targets never change."""
    dm = DemoDataModule(make_dataset(lengths=(12, 12, 12, 12)), batch_size=4, shuffle=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert not torch.equal(batch["image"][:, 1], batch["image"][:, 0])  # frames differ
    k = 5
    spans = set()
    for seed in range(8):
        out = augment_batch(batch, AugmentConfig(image_hold=1.0, image_hold_steps=k),
                            torch.Generator().manual_seed(seed))
        assert torch.equal(out["target"], batch["target"])
        assert torch.equal(out["joint_in"], batch["joint"])
        for i in range(4):
            span = leading_run(out["image"][i], batch["image"][i, 0])
            assert 1 <= span <= k
            assert torch.equal(out["image"][i, span:], batch["image"][i, span:])
            spans.add(span)
    assert len(spans) > 1  # the prefix length is drawn, not fixed
    never = augment_batch(batch, AugmentConfig(image_hold=0.0, image_hold_steps=k))
    assert torch.equal(never["image"], batch["image"])


def test_image_hold_at_stages_also_holds_each_later_start_from_neutral() -> None:
    """image_hold_at="stages": besides the first frame, the last neutral frame before a later
    start of motion (consecutive's pick after the drag) is held over its next 1..k steps; a
    neutral tail before padding is no start; "start" leaves the later start alone."""
    b, t, k = 3, 30, 3
    image = torch.rand(b, t, 3, 4, 4)
    neutral = torch.zeros(b, t, dtype=torch.bool)
    neutral[:, 0] = neutral[:, 14:16] = neutral[:, 26:28] = True
    mask = torch.ones(b, t, dtype=torch.bool)
    mask[:, 28:] = False  # padding after a neutral tail
    assert later_anchors(neutral[0], mask[0]) == [15]

    def leading(out: Tensor, i: int, a: int) -> int:
        return leading_run(out[i, a:], image[i, a])

    spans = set()
    for seed in range(6):
        cfg = AugmentConfig(image_hold=1.0, image_hold_steps=k, image_hold_at="stages")
        out = hold_images(image, neutral, mask, cfg, torch.Generator().manual_seed(seed))
        for i in range(b):
            assert 1 <= leading(out, i, 0) <= k and 1 <= leading(out, i, 15) <= k
            spans.add(leading(out, i, 15))
            assert torch.equal(out[i, 15 + k:], image[i, 15 + k:])  # the tail is untouched
        start = hold_images(image, neutral, mask, AugmentConfig(image_hold=1.0, image_hold_steps=k),
                            torch.Generator().manual_seed(seed))
        assert torch.equal(start[:, 4:], image[:, 4:])
    assert len(spans) > 1
    with pytest.raises(ValueError, match="augment.image_hold_at"):
        AugmentConfig(image_hold_at="middle")


def test_tail_hold_continues_each_sequence_at_its_final_rest(make_dataset) -> None:
    """tail_hold_steps=k: every sequence gets k more steps, all equal to its last valid frame
    (images, input joints, targets), inside the mask; what came before is untouched."""
    dm = DemoDataModule(make_dataset(lengths=(12, 8, 10)), batch_size=3, shuffle=False,
                        bucket_by_length=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    k = 4
    out = augment_batch(batch, AugmentConfig(tail_hold_steps=k))
    lengths = batch["length"].tolist()
    assert out["length"].tolist() == [n + k for n in lengths]
    assert out["image"].shape[1] == batch["image"].shape[1] + k
    for i, n in enumerate(lengths):
        assert out["mask"][i].sum() == n + k and out["mask"][i, : n + k].all()
        for key in ("image", "joint_in", "target"):
            assert torch.equal(out[key][i, :n], batch[key][i, :n])
            assert torch.equal(out[key][i, n:n + k], batch[key][i, n - 1:n].expand_as(
                out[key][i, n:n + k]))
        assert not out["neutral"][i, n + k:].any()  # padding stays out of every loss
    with pytest.raises(ValueError, match="augment.tail_hold_steps"):
        AugmentConfig(tail_hold_steps=2.5)


def test_tail_hold_skips_the_motions_it_is_told_to(make_dataset) -> None:
    """tail_hold_skip=[dragging]: dragging sequences keep their length (the extra steps are
    padding, out of the mask); the others get the held steps in the loss."""
    path = make_dataset(lengths=(10, 10, 10), motions=("picking", "dragging", "consecutive"))
    dm = DemoDataModule(path, batch_size=3, shuffle=False, bucket_by_length=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert batch["motion"].tolist() == [0, 1, 2]  # dava_sim.layouts.MOTIONS order
    out = augment_batch(batch, AugmentConfig(tail_hold_steps=4, tail_hold_skip=("dragging",)))
    assert out["length"].tolist() == [14, 10, 14]
    assert out["mask"].sum(1).tolist() == [14, 10, 14] and out["image"].shape[1] == 14
    assert not out["neutral"][1, 10:].any()
    with pytest.raises(ValueError, match="augment.tail_hold_skip: unknown motion"):
        AugmentConfig(tail_hold_steps=4, tail_hold_skip=("draging",))


def test_wrong_schema_version_is_a_clear_error(make_dataset) -> None:
    path = make_dataset()
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 99
    with pytest.raises(DatasetError, match="schema version 99.*dava-collect"):
        DemoDataModule(path).setup()


def test_missing_key_is_a_clear_error(make_dataset) -> None:
    path = make_dataset()
    with h5py.File(path, "r+") as f:
        del f["train/ep_0001/joint"]
    with pytest.raises(DatasetError, match=r"ep_0001.*lacks \['joint'\]"):
        DemoDataModule(path).setup()


def test_missing_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        DemoDataModule(tmp_path / "nope.h5").setup()


@pytest.mark.parametrize("bad", [{"joint_noise": -0.1}, {"brightness": float("nan")},
                                 {"joint_dropout": 1.5}, {"joint_hold_steps": 2.5},
                                 {"joint_hold_steps": -1}, {"image_hold": 1.5},
                                 {"image_hold_steps": 1.5},
                                 {"image_hold": 0.5, "image_hold_steps": 0}])
def test_augment_config_refuses_bad_amounts(bad: dict) -> None:
    key = next(iter(bad))
    with pytest.raises(ValueError, match=f"augment.{key}"):
        AugmentConfig(**bad)


def test_augment_config_takes_a_whole_float_hold() -> None:
    # fit_model(augment=...) callers pass plain floats; 3.0 means three steps
    assert AugmentConfig(joint_hold_steps=3.0).joint_hold_steps == 3


def test_motion_repeat_takes_a_motions_episodes_k_times(make_dataset) -> None:
    path = make_dataset(lengths=(12, 8, 10, 9), motions=("picking", "dragging"))
    plain = DemoDataModule(path, shuffle=False)
    plain.setup("fit")
    twice = DemoDataModule(path, shuffle=False, motion_repeat={"picking": 2})
    twice.setup("fit")
    # episodes 0 and 2 are picking: each taken twice, next to itself; dragging once
    assert [int(it["joint"].shape[0]) for it in twice.train_set.items] == [12, 12, 8, 10, 10, 9]
    assert len(twice.val_set) == len(plain.val_set)  # validation is never repeated
    # the normalisation is the plain one: fitted on each episode once
    assert twice.normalizer.to_dict() == plain.normalizer.to_dict()
    assert twice.hparams["motion_repeat"] == {"picking": 2}


@pytest.mark.parametrize("repeat, message", [
    ({"grasping": 2}, "motion_repeat: unknown motion 'grasping'; valid motions: picking, "
                      "dragging, consecutive"),
    ({"picking": 0}, "motion_repeat.picking must be a whole number >= 1, got 0"),
    ({"picking": 1.5}, "motion_repeat.picking must be a whole number >= 1, got 1.5"),
])
def test_bad_motion_repeat_is_refused_before_loading(repeat, message) -> None:
    with pytest.raises(ValueError) as err:
        DemoDataModule("/nonexistent.h5", motion_repeat=repeat)
    assert message in str(err.value)


def test_pick_after_drag_copies_add_each_consecutive_pick_half_as_its_own_episode(
        make_dataset) -> None:
    # episodes 0 and 2 picking (70 frames), 1 consecutive (120), 3 consecutive (90)
    path = make_dataset(lengths=(70, 120, 70, 90), motions=("picking", "consecutive"))
    plain = DemoDataModule(path, shuffle=False)
    plain.setup("fit")
    dm = DemoDataModule(path, shuffle=False, pick_after_drag_copies=2)
    dm.setup("fit")
    start = PICK_HALF_START
    assert start == 60  # the drag's 60 frames; the half begins at the neutral frame after them
    lengths = [int(it["joint"].shape[0]) for it in dm.train_set.items]
    assert lengths == [70, 120, 70, 90, 60, 60, 30, 30]  # the halves, each twice, after the rest
    data = read_dataset(path)
    cons = [ep for ep in data.splits["train"] if ep.motion == "consecutive"]
    halves = pick_after_drag_halves(cons, copies=1)
    for half, ep in zip(halves, cons, strict=True):
        assert half.name == f"{ep.name}/pick" and half.motion == "consecutive"
        assert np.array_equal(half.image, ep.image[start:])
        assert np.array_equal(half.action, ep.action[start:])
        assert np.array_equal(half.privileged["object_uv"], ep.privileged["object_uv"][start:])
    # items are the halves' frames, scaled as every episode is; the scaling is the plain one
    assert torch.equal(dm.train_set.items[4]["target"], plain.train_set.items[1]["target"][start:])
    assert dm.normalizer.to_dict() == plain.normalizer.to_dict()
    assert len(dm.val_set) == len(plain.val_set)  # validation untouched
    assert dm.hparams["pick_after_drag_copies"] == 2


def test_pick_after_drag_copies_refuses_bad_counts_and_short_episodes(make_dataset) -> None:
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="pick_after_drag_copies must be a whole number"):
            DemoDataModule("/nonexistent.h5", pick_after_drag_copies=bad)
    path = make_dataset(lengths=(12, 20), motions=("picking", "consecutive"))
    with pytest.raises(DatasetError, match="has no pick after frame 60"):
        DemoDataModule(path, pick_after_drag_copies=1).setup("fit")
