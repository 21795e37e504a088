"""Frame centering (data.frame_gain): the model's input frame minus the mean training frame,
times a gain. Fitted by fit_model from the training split, carried by the checkpoint, applied
alike in teacher forcing and in the closed loop, for all six models."""

from __future__ import annotations

import dava_baselines  # noqa: F401  (registers the baselines)
import numpy as np
import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.evaluation.policy import ModelPolicy, load_module
from dava_core.models.frame import FrameCentering
from dava_core.models.lightning_module import SequenceLightningModule
from dava_core.models.registry import build_module, register_model
from dava_core.training.train import fit_model

J = 8


def test_centering_subtracts_the_mean_and_scales() -> None:
    fc = FrameCentering((4, 5), gain=4.0)
    mean = torch.rand(3, 4, 5)
    fc.fit(mean)
    x = torch.rand(2, 6, 3, 4, 5)
    torch.testing.assert_close(fc(x), (x - mean) * 4.0)
    with pytest.raises(ValueError, match=r"mean frame of shape \(3, 5, 4\)"):
        fc.fit(torch.rand(3, 5, 4))
    with pytest.raises(ValueError, match="fitted on"):
        fc(torch.rand(2, 3, 8, 8))
    with pytest.raises(ValueError, match="gain must be > 0"):
        FrameCentering((4, 5), gain=0.0)


def test_mean_frame_is_the_training_splits(make_dataset) -> None:
    data = make_dataset(lengths=(12, 8), val_lengths=(9,))
    dm = DemoDataModule(data, motion_repeat={"picking": 3})  # repeats do not weigh the mean
    dm.setup()
    frames = np.concatenate([ep.image for ep in dm._data.splits["train"]])
    want = torch.from_numpy(frames.astype(np.float64).mean(0) / 255).permute(2, 0, 1).float()
    torch.testing.assert_close(dm.mean_frame(), want)


@pytest.mark.parametrize("name", ["active_layered", "vanilla_fcn", "fcn_attention"])
def test_fit_centres_frames_and_the_checkpoint_carries_the_mean(name, tmp_path,
                                                               synth_writer) -> None:
    data = synth_writer(tmp_path, lengths=(10, 11), val_lengths=(9,))
    ckpt, _ = fit_model(name, {"path": data, "frame_gain": 4.0}, {"max_epochs": 1},
                        tmp_path / "run", seed=0, progress_bar=False)
    dm = DemoDataModule(data)
    dm.setup()
    module = load_module(ckpt)
    assert module.hparams["frame_gain"] == 4.0
    torch.testing.assert_close(module.model.frame.mean, dm.mean_frame())
    # the centred input reaches the model: other frames than a zero mean would give
    ep = dm._data.splits["train"][0]
    img, jn = module.normalizer.model_inputs(ep.image, ep.joint)
    with torch.no_grad():
        out = module.eval()(img[None], jn[None])["joint"]
        module.model.frame.mean.zero_()
        blind = module(img[None], jn[None])["joint"]
    assert not torch.allclose(out, blind)
    # closed loop (ModelPolicy.step) equals teacher forcing with the centring in both
    module = load_module(ckpt)
    policy = ModelPolicy(module, "cpu")
    policy.reset(1)
    steps = [policy.step(ep.image[t][None], ep.joint[t][None])[0][0] for t in range(ep.length)]
    with torch.no_grad():
        tf = module.eval()(img[None], jn[None])["joint"][0]
    np.testing.assert_allclose(np.stack(steps), module.normalizer.denormalize_joint_np(tf.numpy()),
                               rtol=1e-4, atol=1e-5)


def test_frame_gain_on_a_model_without_centering_is_an_error() -> None:
    class Plain(torch.nn.Module):
        def init_state(self, batch_size: int) -> None:
            return None

    class PlainModule(SequenceLightningModule):
        def build_model(self, cfg):
            return Plain()

    register_model("test_plain_frame", PlainModule, overwrite=True)
    with pytest.raises(ValueError, match="does not take frame centering.*frame_gain=0"):
        build_module("test_plain_frame", joint_dim=J, image_size=[8, 8], frame_gain=4.0)
    with pytest.raises(ValueError, match="frame_gain must be >= 0"):
        build_module("active_layered", joint_dim=J, image_size=[8, 8], frame_gain=-1.0)
