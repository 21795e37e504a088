"""Action chunking with temporal ensembling (dava_core.models.chunking) for all six models:
the chunk's targets, the loss, closed loop against teacher forcing, the ensemble's arithmetic
and that a chunk of 1 is the model as it was."""

from __future__ import annotations

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import pytest
import torch
from dava_core.models.chunking import TemporalEnsemble, chunk_targets, joint_loss
from dava_core.models.registry import build_module

MODELS = ["active_layered", "active_single", "passive_layered", "passive_single",
          "vanilla_fcn", "fcn_attention"]
B, T, J, K = 2, 6, 8, 3


def _batch(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(B, T, dtype=torch.bool)
    mask[1, 4:] = False  # the second sequence is 4 steps long
    return {"image": torch.rand(B, T, 3, 64, 64, generator=g),
            "joint_in": torch.rand(B, T, J, generator=g),
            "joint": torch.rand(B, T, J, generator=g), "target": torch.rand(B, T, J, generator=g),
            "mask": mask, "neutral": torch.zeros(B, T, dtype=torch.bool),
            "length": mask.sum(1)}


def test_chunk_targets_are_the_next_commands_where_they_exist() -> None:
    target = torch.arange(B * T, dtype=torch.float32).reshape(B, T, 1)
    mask = torch.tensor([[True] * T, [True] * 4 + [False] * (T - 4)])
    targets, valid = chunk_targets(target, mask, K)
    assert targets.shape == (B, T, K, 1) and valid.shape == (B, T, K)
    for b in range(B):
        for t in range(T):
            for i in range(K):
                ok = bool(mask[b, t]) and t + i < T and bool(mask[b, t + i])
                assert bool(valid[b, t, i]) == ok, (b, t, i)
                if ok:
                    assert targets[b, t, i, 0] == target[b, t + i, 0]


def test_the_chunk_loss_counts_only_existing_offsets() -> None:
    batch = _batch()
    targets, valid = chunk_targets(batch["target"], batch["mask"], K)
    pred = targets.clone()
    pred[~valid] = 1e6  # anything where no command exists must not count
    losses = joint_loss({"joint": pred[:, :, 0], "joint_chunk": pred}, batch["target"],
                        batch["mask"])
    assert float(losses["loss_chunk"]) == 0.0 and float(losses["loss_joint"]) == 0.0
    pred[0, 0, 2] += 1.0  # one existing offset off by 1 in each of the J joints
    losses = joint_loss({"joint": pred[:, :, 0], "joint_chunk": pred}, batch["target"],
                        batch["mask"])
    assert float(losses["loss_chunk"]) == pytest.approx(1.0 / int(valid.sum()))


@pytest.mark.parametrize("name", MODELS)
def test_chunk_of_one_is_the_model_as_it_was(name: str) -> None:
    torch.manual_seed(0)
    plain = build_module(name, joint_dim=J, image_size=[64, 64])
    torch.manual_seed(0)
    one = build_module(name, joint_dim=J, image_size=[64, 64], model={"action_chunk": 1})
    assert {k: v.shape for k, v in plain.state_dict().items()} == \
        {k: v.shape for k, v in one.state_dict().items()}
    batch = _batch()
    a, b = plain.compute_losses(batch), one.compute_losses(batch)
    assert "loss_chunk" not in a and a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("name", MODELS)
def test_closed_loop_chunks_equal_teacher_forced_chunks(name: str) -> None:
    torch.manual_seed(0)
    module = build_module(name, joint_dim=J, image_size=[64, 64],
                          model={"action_chunk": K}).eval()
    batch = _batch(1)
    with torch.no_grad():
        forced = module.model(batch["image"], batch["joint_in"])
        state = module.model.init_state(B)
        steps = []
        for t in range(T):
            out, state = module.model.step(batch["image"][:, t], batch["joint_in"][:, t], state)
            steps.append(out["joint_chunk"])
    assert forced["joint_chunk"].shape == (B, T, K, J)
    assert torch.allclose(torch.stack(steps, 1), forced["joint_chunk"], atol=1e-5)
    assert torch.equal(forced["joint"], forced["joint_chunk"][:, :, 0])
    losses = module.compute_losses(batch)
    assert {"loss_joint", "loss_chunk"} <= losses.keys()


@pytest.mark.parametrize("decay", [0.0, 0.5])
def test_the_ensemble_averages_every_prediction_made_for_the_step(decay: float) -> None:
    k, steps = 4, 7
    ens = TemporalEnsemble(k, decay)
    ens.reset()
    # the chunk predicted at step s says "s * 10 + i" for step s + i
    for t in range(steps):
        chunk = torch.tensor([[[t * 10.0 + i] for i in range(k)]])  # (1, k, 1)
        got = float(ens.step(chunk)[0, 0])
        made_at = list(range(max(0, t - k + 1), t + 1))  # oldest first
        preds = torch.tensor([s * 10.0 + (t - s) for s in made_at])
        w = torch.exp(-decay * torch.arange(len(made_at), dtype=torch.float32))
        assert got == pytest.approx(float((preds * w).sum() / w.sum()), rel=1e-6), t
    ens.reset()
    assert float(ens.step(torch.full((1, k, 1), 3.0))[0, 0]) == pytest.approx(3.0)
    with pytest.raises(ValueError, match="chunk has 2 offsets, the ensemble 4"):
        ens.step(torch.zeros(1, 2, 1))


@pytest.mark.parametrize("bad, message", [
    ({"action_chunk": 0}, "action_chunk must be an integer >= 1"),
    ({"action_chunk": 2.5}, "action_chunk must be an integer >= 1"),
    ({"chunk_decay": -0.1}, "chunk_decay must be >= 0"),
])
@pytest.mark.parametrize("name", ["active_layered", "vanilla_fcn", "fcn_attention"])
def test_bad_chunk_settings_are_refused(name: str, bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build_module(name, joint_dim=J, image_size=[64, 64], model=bad)


def test_the_policy_of_a_chunked_model_applies_the_ensemble() -> None:
    """ModelPolicy runs a model trained with an action chunk through its temporal ensemble
    (decay from the checkpoint's model config); without a chunk it applies ``joint`` as is."""
    import numpy as np
    from dava_core.evaluation.policy import ModelPolicy

    torch.manual_seed(0)
    module = build_module("active_layered", joint_dim=J, image_size=[64, 64],
                          model={"action_chunk": K, "chunk_decay": 0.3})
    policy = ModelPolicy(module)
    assert policy.ensemble is not None and policy.ensemble.decay == 0.3
    g = np.random.default_rng(0)
    images = g.integers(0, 256, (T, B, 64, 64, 3), dtype=np.uint8)
    joints = g.random((T, B, J), dtype=np.float32)
    policy.reset(B)
    expected = TemporalEnsemble(K, 0.3)
    state = module.model.init_state(B)
    for t in range(T):
        command, _ = policy.step(images[t], joints[t])
        img, jn = module.normalizer.model_inputs(images[t], joints[t])
        with torch.no_grad():
            out, state = module.model.step(img, jn, state)
        want = module.normalizer.denormalize_joint_np(expected.step(out["joint_chunk"]).numpy())
        np.testing.assert_allclose(command, want, atol=1e-5)
        if t == 0:  # only one prediction exists for step 0: the chunk's offset 0
            np.testing.assert_allclose(
                command, module.normalizer.denormalize_joint_np(out["joint"].numpy()), atol=1e-6)
    assert ModelPolicy(build_module("active_layered", joint_dim=J,
                                    image_size=[64, 64])).ensemble is None
