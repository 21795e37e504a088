"""The plan prior (dava_core.models.plan_prior) for all six models: the command is the weighted
plans at the step plus the readout's residual, closed loop equals teacher forcing, windows of
time index the plans on, the plans are the training split's and travel in the checkpoint, and
bad settings are refused."""

from __future__ import annotations

from pathlib import Path

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import numpy as np
import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.data.windows import window_bounds
from dava_core.models.chunking import PLAN_MOTIONS
from dava_core.models.plan_prior import PLAN_STEPS, PlanPrior
from dava_core.models.registry import build_module
from dava_core.models.stepping import step_through

MODELS = ["active_layered", "active_single", "passive_layered", "passive_single",
          "vanilla_fcn", "fcn_attention"]
B, T, J, S = 2, 7, 8, 64


def _plans(seed: int = 0, lengths=(5, 4, PLAN_STEPS)) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {m: torch.rand(n, J, generator=g) for m, n in zip(PLAN_MOTIONS, lengths, strict=True)}


def _module(name: str, **model):
    torch.manual_seed(0)
    module = build_module(name, joint_dim=J, image_size=[S, S],
                          model={"plan_prior": True, **model}).eval()
    module.fit_plans(_plans())
    return module


def _inputs(seed: int = 1, t: int = T) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, t, 3, S, S, generator=g), torch.rand(B, t, J, generator=g)


@pytest.mark.parametrize("name", MODELS)
def test_the_command_is_the_weighted_plans_plus_the_residual(name: str) -> None:
    module = _module(name)
    assert module.has_plan_prior and isinstance(module.model, PlanPrior)
    img, joint = _inputs()
    with torch.no_grad():
        out = module.model(img, joint)
        inner = module.model.inner(img, joint)  # the readout alone: residual and logits
    w = torch.softmax(inner["plan_logits"], -1)
    torch.testing.assert_close(out["plan_weights"], w)
    assert torch.allclose(w.sum(-1), torch.ones(B, T))
    plans = _plans()
    for b in range(B):
        for t in range(T):
            # plans shorter than the step hold their last command
            at = [plans[m][min(t, len(plans[m]) - 1)] for m in PLAN_MOTIONS]
            expected = inner["joint"][b, t] + sum(w[b, t, i] * at[i] for i in range(len(at)))
            torch.testing.assert_close(out["joint"][b, t], expected, rtol=1e-5, atol=1e-6)
    assert "plan_logits" not in out


@pytest.mark.parametrize("name", MODELS)
def test_closed_loop_equals_teacher_forcing(name: str) -> None:
    module = _module(name)
    img, joint = _inputs(2)
    with torch.no_grad():
        forced = module.model(img, joint)
        stepped, (_, t) = step_through(module.model, img, joint)
    assert int(t) == T
    for key in ("joint", "plan_weights"):
        torch.testing.assert_close(stepped[key], forced[key], rtol=1e-5, atol=1e-5, msg=key)


@pytest.mark.parametrize("name", ["active_layered", "vanilla_fcn"])
def test_windows_of_time_index_the_plans_on(name: str) -> None:
    module = _module(name)
    img, joint = _inputs(3, t=10)
    with torch.no_grad():
        whole, _ = module.model.forward_from(img, joint, None)
        parts, state = [], None
        for t0, t1 in window_bounds(10, 4):
            out, state = module.model.forward_from(img[:, t0:t1], joint[:, t0:t1], state)
            parts.append(out["joint"])
    torch.testing.assert_close(torch.cat(parts, 1), whole["joint"], rtol=1e-5, atol=1e-5)


def test_an_action_chunk_adds_the_plan_of_each_offset() -> None:
    module = _module("active_single", action_chunk=3)
    img, joint = _inputs(4)
    with torch.no_grad():
        out = module.model(img, joint)
        inner = module.model.inner(img, joint)
        stepped, _ = step_through(module.model, img, joint)
    w = out["plan_weights"]
    for i in range(3):
        t = (torch.arange(T) + i).clamp(max=PLAN_STEPS - 1)
        prior = torch.einsum("btm,mtj->btj", w, module.model.plans[:, t])
        torch.testing.assert_close(out["joint_chunk"][:, :, i], inner["joint_chunk"][:, :, i]
                                   + prior, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["joint"], out["joint_chunk"][:, :, 0])
    torch.testing.assert_close(stepped["joint_chunk"], out["joint_chunk"], rtol=1e-5,
                               atol=1e-5)


def test_without_the_prior_the_model_is_as_it_was() -> None:
    torch.manual_seed(0)
    plain = build_module("active_layered", joint_dim=J, image_size=[S, S])
    assert not plain.has_plan_prior and "plan_logits" not in plain.model(*_inputs())
    with_prior = _module("active_layered")
    extra = {k: v.shape for k, v in with_prior.state_dict().items()}
    assert extra["model.plans"] == (len(PLAN_MOTIONS), PLAN_STEPS, J)
    # the readout grows by one logit per motion, nothing else changes shape
    assert extra["model.inner.predictor.out_joint.weight"][0] == J + len(PLAN_MOTIONS)
    assert plain.state_dict()["model.predictor.out_joint.weight"].shape[0] == J


def test_the_training_plans_are_each_motions_mean_command(make_dataset) -> None:
    path = make_dataset(lengths=(12, 8, 10, 6, 9, 7), val_lengths=(),
                        motions=PLAN_MOTIONS)
    dm = DemoDataModule(path, batch_size=2)
    dm.setup()
    plans = dm.mean_plans()
    train = dm._require().splits["train"]
    for motion in PLAN_MOTIONS:
        eps = [ep for ep in train if ep.motion == motion]
        n = max(len(ep.action) for ep in eps)
        held = [np.concatenate([ep.action, np.repeat(ep.action[-1:], n - len(ep.action), 0)])
                for ep in eps]
        expected = dm.normalizer.normalize_joint(torch.from_numpy(np.mean(held, 0)))
        torch.testing.assert_close(plans[motion], expected.float())


def test_fit_model_fits_the_plans_and_the_checkpoint_keeps_them(make_dataset,
                                                               tmp_path: Path) -> None:
    from dava_core.evaluation.policy import load_policy
    from dava_core.training.train import fit_model

    path = make_dataset(lengths=(12, 8, 10, 6, 9, 7), val_lengths=(), motions=PLAN_MOTIONS)
    ckpt, trainer = fit_model({"name": "active_single", "plan_prior": True},
                              {"path": path, "batch_size": 2},
                              {"max_epochs": 1, "accelerator": "cpu"}, tmp_path / "fit",
                              seed=0, progress_bar=False)
    dm = DemoDataModule(path, batch_size=2)
    dm.setup()
    fitted = trainer.lightning_module.model.plans
    for i, motion in enumerate(PLAN_MOTIONS):
        plan = dm.mean_plans()[motion]
        torch.testing.assert_close(fitted[i, :len(plan)], plan)
        torch.testing.assert_close(fitted[i, len(plan):], plan[-1:].expand(
            PLAN_STEPS - len(plan), J))
    policy = load_policy(ckpt)
    torch.testing.assert_close(policy.module.model.plans, fitted)


def test_bad_plans_and_settings_are_refused() -> None:
    module = _module("passive_single")
    plans = _plans()
    with pytest.raises(ValueError, match="missing \\['dragging'\\]"):
        module.fit_plans({k: v for k, v in plans.items() if k != "dragging"})
    with pytest.raises(ValueError, match="the picking plan has shape"):
        module.fit_plans({**plans, "picking": torch.zeros(3, J + 1)})
    with pytest.raises(ValueError, match=f"1 <= T <= {PLAN_STEPS}"):
        module.fit_plans({**plans, "picking": torch.zeros(PLAN_STEPS + 1, J)})
    with pytest.raises(ValueError, match="plan_prior and joint_residual"):
        build_module("vanilla_fcn", joint_dim=J, image_size=[S, S],
                     model={"plan_prior": True, "joint_residual": True})
    plain = build_module("vanilla_fcn", joint_dim=J, image_size=[S, S])
    with pytest.raises(ValueError, match="built without plan_prior"):
        plain.fit_plans(plans)
