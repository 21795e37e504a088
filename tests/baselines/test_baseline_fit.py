"""Each baseline fits two short demonstrations: joint loss down >= 10x, image loss falls."""

from __future__ import annotations

import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.models.registry import build_module

ITERS = 60


@pytest.mark.parametrize("name", ["vanilla_fcn", "fcn_attention"])
def test_fits_two_short_sequences(name: str, disc_writer, tmp_path) -> None:
    dm = DemoDataModule(disc_writer(tmp_path, lengths=(12, 10)), batch_size=2, shuffle=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert batch["mask"].shape == (2, 12) and not batch["mask"].all()  # one padded episode
    torch.manual_seed(0)
    module = build_module(name, joint_dim=dm.joint_dim, image_size=list(dm.image_size),
                          lr=3e-3, normalizer=dm.normalizer.to_dict())
    opt = module.configure_optimizers()
    first = last = None
    for _ in range(ITERS):
        losses = module.compute_losses(batch)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        opt.step()
        last = {k: float(v.detach()) for k, v in losses.items()}
        first = first or last
    assert last["loss_joint"] <= first["loss_joint"] / 10, (first, last)
    assert last["loss_image"] < 0.5 * first["loss_image"], (first, last)
