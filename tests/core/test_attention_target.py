"""The attention-target loss: batches carry where the scene's parts are in the frame each step
shows (``target_uv``), and ``loss.alpha_target`` pulls the named heads there."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from dava_core.data.datamodule import (
    UV_TARGETS,
    AugmentConfig,
    Collate,
    EpisodeDataset,
)
from dava_core.data.normalize import Normalizer
from dava_core.models.loss import LossConfig, attention_target_loss, bidirectional_loss
from dava_core.models.registry import build_module
from dava_sim.dataset import Episode


def uv_episode(seed: int, t: int, size: int = 16) -> Episode:
    """An episode whose frame i has every pixel = i (so a batch step says which frame it shows)
    and whose part k sits at ``(i / 100, k / 10)`` in frame i."""
    r = np.random.default_rng(seed)
    image = np.broadcast_to(np.arange(t, dtype=np.uint8)[:, None, None, None],
                            (t, size, size, 3)).copy()
    joint = r.uniform(-0.5, 0.5, (t, 8)).astype(np.float32)
    privileged = {}
    for k, name in enumerate(UV_TARGETS):
        privileged[f"{name}_uv"] = np.stack(
            [np.arange(t) / 100.0, np.full(t, k / 10.0)], 1).astype(np.float32)
        privileged[name] = np.zeros((t, 3), np.float32)
    phase = np.ones(t, np.int8)
    phase[:2] = 0
    return Episode(motion="picking", image=image, joint=joint, action=joint.copy(), phase=phase,
                   privileged=privileged, layout={}, seed=seed)


def items(lengths=(10, 7)) -> list[dict]:
    episodes = [uv_episode(i, t) for i, t in enumerate(lengths)]
    return EpisodeDataset(episodes, Normalizer.identity(8), neutral_index=0).items


def test_batches_carry_each_parts_position_padded_like_the_frames() -> None:
    batch = Collate()(items())
    uv = batch["target_uv"]
    assert uv.shape == (2, 10, len(UV_TARGETS), 2) and uv.dtype == torch.float32
    assert torch.allclose(uv[0, :, 0, 0], torch.arange(10) / 100.0)
    assert torch.allclose(uv[1, :, 2, 1], torch.full((10,), 0.2))
    assert torch.allclose(uv[1, 7:, 0, 0], torch.full((3,), 0.06))  # padding repeats step 6


def test_an_episode_without_the_projections_gives_no_positions() -> None:
    ep = uv_episode(0, 5)
    del ep.privileged["tool_blade_uv"]
    ds = EpisodeDataset([ep], Normalizer.identity(8), neutral_index=0)
    assert "target_uv" not in Collate()(ds.items)


def test_held_and_extended_frames_keep_their_positions() -> None:
    """Under image hold and tail hold, step t's positions are those of the frame it shows."""
    cfg = AugmentConfig(image_hold=1.0, image_hold_steps=4, tail_hold_steps=3)
    torch.manual_seed(0)
    batch = Collate(cfg)(items((10, 7, 9)))
    shown = (batch["image"][:, :, 0, 0, 0] * 255).round()  # (B, T): the frame index shown
    steps = torch.arange(shown.shape[1]).expand_as(shown)
    assert (shown[:, :4] != steps[:, :4]).any()  # some steps show an earlier frame (held)
    assert (shown[:, -3:] != steps[:, -3:]).all()  # the tail shows the last real frame
    valid = batch["mask"]
    assert torch.allclose(batch["target_uv"][..., 0, 0][valid], (shown / 100.0)[valid])
    assert batch["target_uv"].shape[1] == batch["image"].shape[1] == 13


def outputs(b: int = 2, t: int = 6, heads: int = 4) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"feat": torch.rand(b, t, heads, 3, generator=g),
            "feat_pred": torch.rand(b, t, heads, 3, generator=g),
            "coords": torch.rand(b, t, heads, 2, generator=g),
            "coord_pred": torch.rand(b, t, heads, 2, generator=g),
            "joint": torch.rand(b, t, 8, generator=g)}


def test_the_loss_is_the_heads_mean_squared_distance_to_their_parts() -> None:
    out = outputs()
    uv = torch.rand(2, 6, len(UV_TARGETS), 2, generator=torch.Generator().manual_seed(1))
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[1, 4:] = False
    target = torch.rand(2, 6, 8)
    heads = ("object", "tool_handle")
    got = attention_target_loss(out["coords"], uv, mask, heads)
    k = [UV_TARGETS.index(h) for h in heads]
    d2 = (out["coords"][:, :, :2] - uv[:, :, k]) ** 2  # (B, T, 2 heads, 2)
    assert torch.allclose(got, d2[mask].mean())
    off = bidirectional_loss(out, target, mask, LossConfig(), target_uv=uv)
    on = bidirectional_loss(out, target, mask, LossConfig(alpha_target=0.5, target_heads=heads),
                            target_uv=uv)
    assert "loss_target" not in off  # off: the paper's loss, nothing more
    assert torch.allclose(on["loss_target"], got)
    assert torch.allclose(on["loss"], off["loss"] + 0.5 * got)


def test_only_the_supervised_heads_get_its_gradient() -> None:
    coords = torch.rand(2, 5, 4, 2, requires_grad=True)
    uv = torch.rand(2, 5, len(UV_TARGETS), 2)
    attention_target_loss(coords, uv, torch.ones(2, 5, dtype=torch.bool),
                          ("object",)).backward()
    assert coords.grad[:, :, 0].abs().sum() > 0
    assert coords.grad[:, :, 1:].abs().sum() == 0


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="target_heads: unknown part.*'bottle'.*object"):
        LossConfig(alpha_target=1.0, target_heads=("bottle",))
    with pytest.raises(ValueError, match="alpha_target must be >= 0"):
        LossConfig(alpha_target=-1.0)
    with pytest.raises(KeyError, match="target_uv.*dava-collect"):
        bidirectional_loss(outputs(), torch.rand(2, 6, 8), torch.ones(2, 6, dtype=torch.bool),
                           LossConfig(alpha_target=1.0))
    with pytest.raises(ValueError, match="name more parts than the model's 1 heads"):
        build_module("active_layered", joint_dim=8, model={"heads": 1},
                     loss={"alpha_target": 1.0, "target_heads": ["object", "tool_handle"]})


def test_a_model_trained_on_it_puts_its_head_on_the_part() -> None:
    """A few dozen updates of the proposed model on the loss alone bring head 0 near the
    object's (moving) position: the loss reaches the attention."""
    torch.manual_seed(0)
    batch = Collate()(items((8, 8)))
    # the object's x follows the frame index, its y the episode: a position the image shows
    module = build_module("active_layered", joint_dim=8,
                          loss={"alpha_target": 1.0, "alpha_joint": 0.0, "alpha_feat": 0.0,
                                "alpha_coord": 0.0})
    opt = torch.optim.Adam(module.parameters(), lr=3e-3)
    first = None
    for _ in range(40):
        losses = module.compute_losses(batch)
        first = float(losses["loss_target"].detach()) if first is None else first
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
    with torch.no_grad():
        assert float(module.compute_losses(batch)["loss_target"]) < 0.25 * first


def test_fcn_attention_takes_it_on_its_keypoints() -> None:
    """FCN Attention (the other model with coordinates) gets the same term, on its keypoints."""
    batch = Collate()(items((8, 8)))
    off = build_module("fcn_attention", joint_dim=8, image_size=[16, 16])
    on = build_module("fcn_attention", joint_dim=8, image_size=[16, 16],
                      loss={"alpha_target": 2.0, "target_heads": ["object"]})
    on.load_state_dict(off.state_dict())
    lo, ln = off.compute_losses(batch), on.compute_losses(batch)
    assert "loss_target" not in lo
    coords = on(batch["image"], batch["joint_in"])["coords"]
    want = attention_target_loss(coords, batch["target_uv"], batch["mask"], ("object",))
    assert torch.allclose(ln["loss_target"], want)
    assert torch.allclose(ln["loss"], lo["loss"] + 2.0 * want)
    with pytest.raises(ValueError, match="target_heads.*'bottle'"):
        build_module("fcn_attention", joint_dim=8, loss={"target_heads": ["bottle"]})


def test_a_dataset_without_projections_is_refused_before_training(make_dataset,
                                                                   tmp_path) -> None:
    from dava_core.training.train import fit_model

    path = make_dataset()  # the synthetic episodes hold the bottle's projection only
    with pytest.raises(ValueError, match=f"which {path} lacks: re-collect it with"):
        fit_model({"name": "active_single", "alpha_target": 1.0}, {"path": path},
                  {"max_epochs": 1, "accelerator": "cpu"}, tmp_path / "fit", seed=0,
                  progress_bar=False)
    assert not (tmp_path / "fit" / "checkpoints").exists()
