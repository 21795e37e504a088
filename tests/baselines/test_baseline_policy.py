"""Baselines through the shared plumbing: fit_model -> checkpoint -> load_policy round trip,
and ModelPolicy (raw units, batched) == teacher forcing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.evaluation.policy import ModelPolicy, Policy, load_module, load_policy
from dava_core.training.train import fit_model

J = 8
NAMES = ["vanilla_fcn", "fcn_attention"]


@pytest.fixture(scope="module", params=NAMES)
def trained(request, tmp_path_factory, disc_writer) -> tuple[str, Path, Path]:
    """(name, last.ckpt, dataset) of a two-epoch fit_model run."""
    name = request.param
    d = tmp_path_factory.mktemp(name)
    data = disc_writer(d, lengths=(10, 8, 9), val_lengths=(9,))
    ckpt, trainer = fit_model(name, {"path": data, "batch_size": 2},
                              {"max_epochs": 2, "val_every_n_epochs": 1}, d / "run", seed=1,
                              progress_bar=False)
    terms = ["loss", "loss_joint", "loss_image"] + (["loss_coord"] if name == "fcn_attention"
                                                     else [])
    for stage in ("train", "val"):
        for term in terms:
            assert f"{stage}/{term}" in trainer.callback_metrics, sorted(trainer.callback_metrics)
    return name, ckpt, data


def _episode_pair(data: Path):
    dm = DemoDataModule(data)
    dm.setup()
    ep = dm._data.splits["train"][0]
    return np.stack([ep.image, ep.image[::-1]]), np.stack([ep.joint, ep.joint[::-1]])


def test_checkpoint_round_trip_through_load_policy(trained) -> None:
    name, ckpt, data = trained
    raw = torch.load(ckpt, weights_only=True)
    assert raw["hyper_parameters"]["model_name"] == name
    assert raw["hyper_parameters"]["image_size"] == [16, 16]
    module = load_module(ckpt)
    policy = load_policy(ckpt, device="cpu", joint_dim=J)
    for key, value in module.state_dict().items():
        assert torch.equal(value, policy.module.state_dict()[key]), key
    images, joints = _episode_pair(data)
    policy.reset(2)
    again = ModelPolicy(load_module(ckpt), "cpu")
    again.reset(2)
    for t in range(4):
        a, info_a = policy.step(images[:, t], joints[:, t])
        b, info_b = again.step(images[:, t], joints[:, t])
        np.testing.assert_array_equal(a, b)
        assert info_a.keys() == info_b.keys()


def test_policy_step_in_raw_units_reproduces_teacher_forcing(trained) -> None:
    name, ckpt, data = trained
    module = load_module(ckpt)
    policy = ModelPolicy(module, "cpu")
    assert isinstance(policy, Policy)
    images, joints = _episode_pair(data)
    policy.reset(2)
    preds, infos = [], []
    for t in range(images.shape[1]):
        nxt, info = policy.step(images[:, t], joints[:, t])
        assert nxt.dtype == np.float32 and nxt.shape == (2, J)
        preds.append(nxt), infos.append(info)
    norm = module.normalizer
    with torch.no_grad():
        out = module.eval()(norm.normalize_image(torch.from_numpy(images.copy())),
                            norm.normalize_joint(torch.from_numpy(joints.copy())))
    expect = norm.denormalize_joint_np(out["joint"].numpy())
    np.testing.assert_allclose(np.stack(preds, 1), expect, rtol=1e-4, atol=1e-5)
    assert infos[0]["image_pred"].shape == (2, 3, 16, 16)
    if name == "fcn_attention":  # keypoints for the video overlays, as the proposed model's
        coords = np.stack([i["coords"] for i in infos], 1)
        assert coords.shape == (2, images.shape[1], 4, 2)
        assert (coords >= 0).all() and (coords <= 1).all()
        np.testing.assert_allclose(coords, out["coords"].numpy(), atol=1e-5)
        assert infos[0]["heatmaps"].shape == (2, 4, 8, 8)
    else:
        assert "coords" not in infos[0]


def test_registry_finds_the_baselines_without_importing_them() -> None:
    """dava_core's registry imports dava_baselines lazily (a fresh interpreter proves it)."""
    import subprocess
    import sys

    code = ("import sys; from dava_core.models.registry import available_models, build_module; "
            "assert 'dava_baselines' not in sys.modules; "
            "m = build_module('fcn_attention', joint_dim=8); "
            "assert {'vanilla_fcn', 'fcn_attention'} <= set(available_models()); "
            "print(type(m).__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "dava_baselines.module"
