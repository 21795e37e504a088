"""Truncated BPTT (``trainer.tbptt_steps``, dava_core.data.windows): windows of a batch carry the
recurrent state, so the windowed forward is the whole forward; an epoch makes one update per
window; one window per batch is plain training."""

from __future__ import annotations

import lightning as L
import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.data.windows import WindowedLoader, split_windows, window_bounds
from dava_core.models.registry import build_module
from dava_core.training.train import fit_model

ALL_MODELS = ["active_layered", "active_single", "passive_layered", "passive_single",
              "vanilla_fcn", "fcn_attention"]
B, T, S, J = 2, 11, 16, 8


def test_window_bounds_cover_the_sequence_and_never_end_on_a_single_step() -> None:
    assert window_bounds(132, 44) == [(0, 44), (44, 88), (88, 132)]
    assert window_bounds(72, 44) == [(0, 44), (44, 72)]
    assert window_bounds(10, 44) == [(0, 10)]
    assert window_bounds(9, 4) == [(0, 4), (4, 9)]  # (8, 9) alone has no next-step pair
    for length in range(2, 40):
        for steps in range(2, 12):
            bounds = window_bounds(length, steps)
            assert bounds[0][0] == 0 and bounds[-1][1] == length
            assert all(a[1] == b[0] for a, b in zip(bounds, bounds[1:], strict=False))
            assert all(t1 - t0 >= 2 or len(bounds) == 1 for t0, t1 in bounds)
    with pytest.raises(ValueError, match="window steps must be >= 2"):
        window_bounds(10, 1)


@pytest.mark.parametrize("name", ALL_MODELS)
def test_windows_with_the_carried_state_compute_the_whole_sequence(name: str) -> None:
    torch.manual_seed(0)
    module = build_module(name, joint_dim=J, image_size=[S, S]).eval()
    img, joint = torch.rand(B, T, 3, S, S), torch.rand(B, T, J)
    with torch.no_grad():
        whole, _ = module.model.forward_from(img, joint, None)
        parts, state = [], None
        for t0, t1 in window_bounds(T, 4):
            out, state = module.model.forward_from(img[:, t0:t1], joint[:, t0:t1], state)
            parts.append(out)
    for key, value in whole.items():
        if value.dim() < 2 or value.shape[1] != T:
            continue
        torch.testing.assert_close(torch.cat([p[key] for p in parts], 1), value,
                                   rtol=1e-5, atol=1e-5, msg=key)


def _module_and_batch(make_dataset, name: str = "active_single"):
    path = make_dataset(lengths=(12, 12, 12, 12), val_lengths=())
    dm = DemoDataModule(path, batch_size=2, shuffle=False, bucket_by_length=True,
                        tbptt_steps=5)
    dm.setup()
    module = build_module(name, joint_dim=J, image_size=[S, S])
    return dm, module


def test_loader_yields_its_length_in_windows_in_time_order(make_dataset) -> None:
    path = make_dataset(lengths=(12, 12, 12, 7, 7), val_lengths=())
    dm = DemoDataModule(path, batch_size=2, bucket_by_length=True, tbptt_steps=5,
                        augment={"tail_hold_steps": 3})
    dm.setup()
    loader = dm.train_dataloader()
    assert isinstance(loader, WindowedLoader)
    windows = list(loader)
    # lengths 15 (12 + tail 3): 3 windows for each of 2 batches; 10 (7 + 3): 2 windows, 1 batch
    assert len(windows) == len(loader) == 3 * 2 + 2
    for w in windows:
        assert w["image"].shape[1] == w["mask"].shape[1] == w["target"].shape[1]
        assert w["length"].shape == (w["mask"].shape[0],)
    for prev, cur in zip(windows, windows[1:], strict=False):
        if cur["window"] > 0:
            assert cur["window"] == prev["window"] + 1
            assert cur["window_batch"] == prev["window_batch"]


def test_split_keeps_every_step_once(make_dataset) -> None:
    path = make_dataset(lengths=(12, 12), val_lengths=())
    dm = DemoDataModule(path, batch_size=2, shuffle=False, bucket_by_length=True)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    windows = split_windows(batch, 5)
    for key in ("image", "joint_in", "target", "mask", "neutral"):
        torch.testing.assert_close(torch.cat([w[key] for w in windows], 1), batch[key])
    assert [w["window"] for w in windows] == [0, 1, 2]


@pytest.mark.filterwarnings("ignore:You are trying to `self.log\\(\\)`")
def test_a_window_without_its_predecessor_is_refused(make_dataset) -> None:
    dm, module = _module_and_batch(make_dataset)
    windows = list(dm.train_dataloader())
    module.training_step(windows[0], 0)  # the first window starts from the initial state
    with pytest.raises(RuntimeError, match="without the state of the window before it"):
        module.training_step(next(w for w in windows if w["window_batch"] == 2
                                  and w["window"] == 1), 1)


@pytest.mark.parametrize("name", ["passive_layered", "vanilla_fcn"])
def test_one_update_per_window_and_one_window_is_plain_training(make_dataset, tmp_path,
                                                                name: str) -> None:
    path = make_dataset(lengths=(12, 12, 12, 12), val_lengths=())
    data = {"path": path, "batch_size": 2, "bucket_by_length": True}
    trainer = {"max_epochs": 2, "lr": 3e-3, "accelerator": "cpu", "gradient_clip_val": 1.0,
               "val_every_n_epochs": 1}
    _, plain = fit_model(name, data, trainer, tmp_path / "plain", seed=3, progress_bar=False)
    _, whole = fit_model(name, data, {**trainer, "tbptt_steps": 50}, tmp_path / "whole", seed=3,
                         progress_bar=False)
    _, windowed = fit_model(name, data, {**trainer, "tbptt_steps": 5}, tmp_path / "windowed",
                            seed=3, progress_bar=False)
    assert plain.global_step == whole.global_step == 2 * 2  # 2 batches per epoch
    assert windowed.global_step == 2 * 2 * 3  # 12 steps in windows of 5: 0-5, 5-10, 10-12
    a, b = plain.lightning_module.state_dict(), whole.lightning_module.state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    c = windowed.lightning_module.state_dict()
    assert any(not torch.equal(a[k], c[k]) for k in a if a[k].is_floating_point())


def test_windows_need_equal_length_batches(make_dataset) -> None:
    path = make_dataset()
    with pytest.raises(ValueError, match="tbptt_steps > 0 needs bucket_by_length"):
        DemoDataModule(path, tbptt_steps=5)
    with pytest.raises(ValueError, match="tbptt_steps must be a whole number"):
        DemoDataModule(path, bucket_by_length=True, tbptt_steps=1)


def test_windowed_training_is_deterministic(make_dataset, tmp_path) -> None:
    path = make_dataset(lengths=(12, 12, 12, 12), val_lengths=())
    data = {"path": path, "batch_size": 2, "bucket_by_length": True,
            "augment": {"joint_dropout": 0.5, "image_noise": 0.01, "tail_hold_steps": 2}}
    trainer = {"max_epochs": 1, "lr": 3e-3, "accelerator": "cpu", "tbptt_steps": 4}
    L.seed_everything(0)
    _, one = fit_model("active_layered", data, trainer, tmp_path / "a", seed=5,
                       progress_bar=False)
    _, two = fit_model("active_layered", data, trainer, tmp_path / "b", seed=5,
                       progress_bar=False)
    a, b = one.lightning_module.state_dict(), two.lightning_module.state_dict()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
