"""Policy interface, checkpoints (fit_model -> load_policy round trip) and the registry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.evaluation.policy import (
    CheckpointError,
    ModelPolicy,
    Policy,
    load_module,
    load_policy,
)
from dava_core.models.lightning_module import SequenceLightningModule
from dava_core.models.model import VARIANTS
from dava_core.models.registry import (
    available_models,
    build_module,
    register_model,
    unregister_model,
)
from dava_core.training.train import fit_model

J = 8


@pytest.fixture(scope="module")
def trained(tmp_path_factory, synth_writer) -> tuple[Path, Path]:
    """One short fit_model run shared by the checkpoint tests: (checkpoint, dataset)."""
    d = tmp_path_factory.mktemp("fit")
    data = synth_writer(d, lengths=(10, 11, 12), val_lengths=(9,))
    ckpt, trainer = fit_model("active_layered", {"path": data},
                              {"max_epochs": 2, "gradient_clip_val": 1.0,
                               "val_every_n_epochs": 1}, d / "run", seed=3, progress_bar=True)
    metrics = trainer.callback_metrics
    for stage in ("train", "val"):
        for term in ("loss", "loss_joint", "loss_feat", "loss_coord", "loss_neutral"):
            assert f"{stage}/{term}" in metrics, sorted(metrics)
    return ckpt, data


def _episode(data: Path, i: int = 0):
    dm = DemoDataModule(data)
    dm.setup()
    return dm._data.splits["train"][i]


def test_checkpoint_loads_weights_only_and_round_trips(trained) -> None:
    ckpt, data = trained
    assert ckpt.name == "last.ckpt" and ckpt.is_file()
    raw = torch.load(ckpt, weights_only=True)
    assert raw["hyper_parameters"]["model_name"] == "active_layered"
    module = load_module(ckpt)
    dm = DemoDataModule(data)
    dm.setup()
    assert torch.equal(module.normalizer.joint_min, dm.normalizer.joint_min)
    assert torch.equal(module.normalizer.joint_max, dm.normalizer.joint_max)
    # predictions from the reloaded module equal those of the weights in the file
    again = load_module(ckpt)
    batch = next(iter(dm.val_dataloader()))
    with torch.no_grad():
        a = module.eval()(batch["image"], batch["joint"])
        b = again.eval()(batch["image"], batch["joint"])
    for k in a:
        assert torch.equal(a[k], b[k]), k


@pytest.mark.parametrize("name", list(VARIANTS))
def test_policy_step_in_raw_units_reproduces_teacher_forcing(trained, name: str) -> None:
    _, data = trained
    dm = DemoDataModule(data)
    dm.setup()
    torch.manual_seed(0)
    module = build_module(name, joint_dim=J, normalizer=dm.normalizer.to_dict())
    ep = _episode(data, 1)
    policy = ModelPolicy(module, "cpu")
    assert isinstance(policy, Policy)
    images = np.stack([ep.image, ep.image[::-1]])  # batch of 2 different sequences
    joints = np.stack([ep.joint, ep.joint[::-1]])
    policy.reset(2)
    preds, coords, states = [], [], []
    for t in range(ep.length):
        nxt, info = policy.step(images[:, t], joints[:, t])
        states.append(info["state/lstm"])
        assert nxt.dtype == np.float32 and nxt.shape == (2, J)
        assert info["coords"].shape == (2, 4, 2) and info["heatmaps"].shape == (2, 4, 2, 2)
        np.testing.assert_allclose(info["heatmaps"].sum((-1, -2)), 1.0, rtol=1e-5)
        preds.append(nxt), coords.append(info["coords"])
    norm = module.normalizer
    with torch.no_grad():
        img_t = norm.normalize_image(torch.from_numpy(images.copy()))
        out = module.eval()(img_t, norm.normalize_joint(torch.from_numpy(joints.copy())))
    expect = norm.denormalize_joint_np(out["joint"].numpy())
    np.testing.assert_allclose(np.stack(preds, 1), expect, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(np.stack(coords, 1), out["coords"].numpy(), atol=1e-5)
    # the recorded LSTM states are the teacher-forced ones too (rollouts save them for PCA)
    np.testing.assert_allclose(np.stack(states, 1), out["state"].numpy(), atol=1e-5)


def test_load_policy_checks_and_reset(trained) -> None:
    ckpt, _ = trained
    policy = load_policy(ckpt, device="cpu", joint_dim=J)
    img = np.zeros((1, 16, 16, 3), np.uint8)
    with pytest.raises(RuntimeError, match="reset"):
        policy.step(img, np.zeros((1, J), np.float32))
    policy.reset(1)
    with pytest.raises(ValueError, match="joint must be"):
        policy.step(img, np.zeros((1, J + 1), np.float32))
    with pytest.raises(ValueError, match="uint8"):
        policy.step(img.astype(np.float32), np.zeros((1, J), np.float32))
    with pytest.raises(CheckpointError, match=f"trained on {J} joints, the robot has 7"):
        load_policy(ckpt, joint_dim=7)


def test_checkpoint_errors_name_the_file_and_fix(trained, tmp_path: Path) -> None:
    ckpt, _ = trained
    with pytest.raises(CheckpointError, match="nope.ckpt does not exist"):
        load_policy(tmp_path / "nope.ckpt")
    short = tmp_path / "short.ckpt"
    short.write_bytes(ckpt.read_bytes()[:2000])
    with pytest.raises(CheckpointError, match="short.ckpt cannot be read.*truncated"):
        load_policy(short)
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"hidden": 3}}, foreign)
    with pytest.raises(CheckpointError, match="not written by a dava"):
        load_policy(foreign)
    plain = tmp_path / "plain.pt"
    torch.save({"w": torch.zeros(2)}, plain)
    with pytest.raises(CheckpointError, match="not a Lightning checkpoint"):
        load_policy(plain)
    wrong_cls = tmp_path / "wrong_cls.ckpt"
    raw = torch.load(ckpt, weights_only=True)
    raw["dava"]["class"] = "somewhere.Else"
    torch.save(raw, wrong_cls)
    with pytest.raises(CheckpointError, match="holds class somewhere.Else"):
        load_policy(wrong_cls)
    mismatch = tmp_path / "mismatch.ckpt"
    raw = torch.load(ckpt, weights_only=True)
    raw["hyper_parameters"]["model"]["modal_hidden"] = 31
    torch.save(raw, mismatch)
    with pytest.raises(CheckpointError, match="does not match model"):
        load_policy(mismatch)


def test_registry_lists_and_rejects_unknown_names() -> None:
    names = available_models()
    assert set(VARIANTS) <= set(names)
    with pytest.raises(ValueError, match="unknown model 'nope'; valid names: .*active_layered"):
        build_module("nope", joint_dim=J)
    with pytest.raises(ValueError, match="query='active'"):
        build_module("active_layered", joint_dim=J, model={"query": "passive"})


def test_subclass_contract_minimal_model() -> None:
    """A new model is two methods and a register call (what the baselines do)."""

    class Last(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lin = torch.nn.Linear(J, J)

        def init_state(self, batch_size: int) -> None:
            return None

        def step(self, image, joint, state):
            return {"joint": self.lin(joint)}, state

    class LastModule(SequenceLightningModule):
        def build_model(self, cfg):
            return Last()

        def compute_losses(self, batch):
            pred = self.model.lin(batch["joint_in"][:, :-1])
            err = ((pred - batch["joint"][:, 1:]) ** 2).mean()
            return {"loss": err, "loss_joint": err}

    register_model("test_last", LastModule, overwrite=True)
    module = build_module("test_last", joint_dim=J)
    assert module.hparams["model_name"] == "test_last"
    policy = ModelPolicy(module)
    policy.reset(3)
    nxt, info = policy.step(np.zeros((3, 8, 8, 3), np.uint8), np.ones((3, J), np.float32))
    assert nxt.shape == (3, J) and info == {}
    with pytest.raises(ValueError, match="already registered"):
        register_model("test_last", lambda **kw: None)
    unregister_model("test_last")


def test_joint_feedback_feeds_the_mix_of_measured_joints_and_the_previous_command(
        trained) -> None:
    """joint_feedback a: step t sees a x measured + (1 - a) x the command of step t - 1; the
    first step after a reset sees the measured joints. Checked against a plain policy fed the
    mixed joints by hand."""
    ckpt, data = trained
    ep = _episode(data, 0)
    a = 0.25
    filtered = load_policy(ckpt, joint_feedback=a)
    plain = load_policy(ckpt)
    for _ in range(2):  # a reset forgets the previous command
        filtered.reset(1), plain.reset(1)
        previous = None
        for t in range(5):
            measured = ep.joint[t][None]
            fed = measured if previous is None else (
                a * measured.astype(np.float64) + (1 - a) * previous).astype(np.float32)
            got, _ = filtered.step(ep.image[t][None], measured)
            want, _ = plain.step(ep.image[t][None], fed)
            np.testing.assert_array_equal(got, want)
            previous = got.astype(np.float64)
    with pytest.raises(ValueError, match=r"joint_feedback=1.5: must be in \[0, 1\]"):
        load_policy(ckpt, joint_feedback=1.5)


def test_held_joint_input_equals_the_teacher_forced_pass_on_held_joints(trained) -> None:
    """joint_input='held': every step sees the first step's measured joints, whatever is
    measured later; the commands are those of the teacher-forced forward over the episode's
    frames with its joints held at the first frame (what joint dropout trains). A reset takes
    the next episode's first joints."""
    ckpt, data = trained
    held = load_policy(ckpt, joint_input="held")
    module = held.module
    for index in (0, 1):
        ep = _episode(data, index)
        t_max = min(6, len(ep.joint))
        held.reset(1)
        got = []
        for t in range(t_max):
            # what is measured after the first step must not matter: feed noise
            measured = ep.joint[t][None] if t == 0 else \
                np.random.default_rng(t).normal(size=(1, ep.joint.shape[1])).astype(np.float32)
            got.append(held.step(ep.image[t][None], measured)[0][0])
        frozen = np.repeat(ep.joint[:1], t_max, 0)
        img, jn = module.normalizer.model_inputs(ep.image[:t_max], frozen)
        with torch.no_grad():
            out = module.model(img[None], jn[None])["joint"][0].numpy()
        want = module.normalizer.denormalize_joint_np(out)
        np.testing.assert_allclose(np.stack(got), want, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="joint_input='frozen': valid: measured, held"):
        load_policy(ckpt, joint_input="frozen")
    with pytest.raises(ValueError, match="leave joint_feedback at 1"):
        load_policy(ckpt, joint_input="held", joint_feedback=0.5)
