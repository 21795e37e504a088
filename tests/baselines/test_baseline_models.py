"""Both baselines as modules: shapes and ranges, closed loop == teacher forcing, masked loss,
config validation and the parameter budget against the proposed model."""

from __future__ import annotations

import pytest
import torch
from dava_baselines import FCNAttentionConfig, VanillaFCNConfig
from dava_baselines.keypoints import gaussian_heatmap, spatial_softmax
from dava_core.models.registry import build_module
from dava_core.models.stepping import step_through

B, T, S, J = 2, 5, 16, 8
NAMES = ["vanilla_fcn", "fcn_attention"]


def make(name: str, seed: int = 0, **model):
    torch.manual_seed(seed)
    return build_module(name, joint_dim=J, model=model, image_size=[S, S])


def inputs(t: int = T, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, t, 3, S, S, generator=g), torch.rand(B, t, J, generator=g)


def test_vanilla_fcn_shapes() -> None:
    out = make("vanilla_fcn")(*inputs())
    assert out["joint"].shape == (B, T, J)
    assert out["image_pred"].shape == (B, T, 3, S, S)
    assert out["feat"].shape == (B, T, 30)
    assert (out["image_pred"] >= 0).all() and (out["image_pred"] <= 1).all()
    assert (out["feat"].abs() <= 1).all()


def test_fcn_attention_shapes_and_keypoint_invariants() -> None:
    out = make("fcn_attention", temperature=0.05)(*inputs())
    n, hw = 4, S // 2  # strides (2, 1, 1)
    assert out["joint"].shape == (B, T, J)
    assert out["image_pred"].shape == (B, T, 3, S, S)
    assert out["coords"].shape == out["coord_pred"].shape == (B, T, n, 2)
    assert out["heatmaps"].shape == (B, T, n, hw, hw)
    torch.testing.assert_close(out["heatmaps"].sum((-1, -2)), torch.ones(B, T, n))
    for key in ("coords", "coord_pred", "image_pred"):
        assert (out[key] >= 0).all() and (out[key] <= 1).all(), key


def test_keypoints_are_x_column_y_row() -> None:
    logits = torch.full((1, 1, 4, 8), -10.0)
    logits[0, 0, 3, 1] = 10.0  # row 3 of 4, column 1 of 8
    coords, maps = spatial_softmax(logits, temperature=1e-2)
    torch.testing.assert_close(coords[0, 0], torch.tensor([1.5 / 8, 3.5 / 4]))
    heat = gaussian_heatmap(coords, 4, 8, width=0.1)
    assert heat.shape == (1, 1, 4, 8) and heat[0, 0].argmax() == 3 * 8 + 1
    torch.testing.assert_close(heat.max(), torch.tensor(1.0))


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_step_reproduces_teacher_forced_forward(name: str, residual: bool) -> None:
    module = make(name, joint_residual=residual).eval()
    img, joint = inputs()
    with torch.no_grad():
        full = module(img, joint)
        stepped, _ = step_through(module.model, img, joint, module.init_state(B))
    assert stepped.keys() == full.keys()
    for key, value in full.items():
        torch.testing.assert_close(stepped[key], value, rtol=1e-5, atol=1e-5, msg=key)


@pytest.mark.parametrize("name", NAMES)
def test_joint_residual_adds_the_input_joints_to_the_same_head(name: str) -> None:
    """As in the attention family: same weights, the command = input joints + the head."""
    img, joint = inputs()
    with torch.no_grad():
        plain = make(name)(img, joint)["joint"]
        residual = make(name, joint_residual=True)(img, joint)["joint"]
    torch.testing.assert_close(residual, plain + joint)


@pytest.mark.parametrize("name", NAMES)
def test_padded_steps_change_neither_loss_nor_gradients(name: str) -> None:
    module = make(name)
    img, joint = inputs()

    def losses_grads(img, joint, mask):
        module.zero_grad()
        batch = {"image": img, "joint": joint, "joint_in": joint, "target": joint * 0.5,
                 "mask": mask}
        losses = module.compute_losses(batch)
        losses["loss"].backward()
        return losses, {n: p.grad.clone() for n, p in module.named_parameters()}

    ref_l, ref_g = losses_grads(img, joint, torch.ones(B, T, dtype=torch.bool))
    g = torch.Generator().manual_seed(5)
    pad_l, pad_g = losses_grads(torch.cat([img, torch.rand(B, 3, 3, S, S, generator=g)], 1),
                                torch.cat([joint, torch.randn(B, 3, J, generator=g) * 9], 1),
                                torch.cat([torch.ones(B, T, dtype=torch.bool),
                                           torch.zeros(B, 3, dtype=torch.bool)], 1))
    expect = {"loss", "loss_joint", "loss_image"} | ({"loss_coord"} if "attention" in name
                                                      else set())
    assert set(ref_l) == expect
    for k in ref_l:
        torch.testing.assert_close(pad_l[k], ref_l[k], rtol=1e-6, atol=1e-7, msg=k)
    for k in ref_g:
        torch.testing.assert_close(pad_g[k], ref_g[k], rtol=1e-4, atol=1e-7, msg=k)


def test_keypoint_loss_reaches_the_key_fcn_unless_stopped() -> None:
    img, joint = inputs()
    batch = {"image": img, "joint": joint, "joint_in": joint, "target": joint,
             "mask": torch.ones(B, T, dtype=torch.bool)}

    def key_grad(stop: bool) -> torch.Tensor:
        torch.manual_seed(0)
        module = build_module("fcn_attention", joint_dim=J, model={"temperature": 0.05},
                              loss={"alpha_joint": 0.0, "alpha_image": 0.0, "alpha_coord": 1.0,
                                    "stop_target_grad": stop})
        module.compute_losses(batch)["loss"].backward()
        return module.model.key_fcn.net[0].weight.grad

    both, stopped = key_grad(False), key_grad(True)
    assert both.abs().sum() > 0 and stopped.abs().sum() > 0  # via the LSTM input: always
    assert not torch.allclose(both, stopped)  # the target side flows unless stopped


def test_configs_validate_and_checkpoint_hparams_are_complete() -> None:
    with pytest.raises(ValueError, match="unknown VanillaFCNConfig key"):
        build_module("vanilla_fcn", joint_dim=J, model={"nope": 1})
    with pytest.raises(ValueError, match="unknown AttentionLossConfig key"):
        build_module("fcn_attention", joint_dim=J, loss={"alpha_feat": 1.0})
    with pytest.raises(ValueError, match="strides needs 3 entries"):
        FCNAttentionConfig(strides=(2, 1))
    with pytest.raises(ValueError, match="divisible"):
        build_module("vanilla_fcn", joint_dim=J, image_size=[20, 20])
    module = build_module("fcn_attention", joint_dim=J, model={"heads": 3})
    assert module.hparams["model"] == {**FCNAttentionConfig().to_dict(), "heads": 3}
    assert module.hparams["loss"]["alpha_coord"] == 0.1
    with pytest.raises(ValueError, match="built for 16x16"):
        make("vanilla_fcn")(torch.rand(1, 2, 3, 32, 32), torch.rand(1, 2, J))


def test_each_baseline_has_at_least_the_proposed_models_parameters() -> None:
    def count(name: str) -> int:
        module = build_module(name, joint_dim=8, image_size=[64, 64])  # the paper's task
        return sum(p.numel() for p in module.parameters())

    proposed = count("active_layered")
    assert count("vanilla_fcn") >= proposed
    assert count("fcn_attention") >= proposed
    assert VanillaFCNConfig().rnn_units == 50  # documented defaults


@pytest.mark.parametrize("name", NAMES)
def test_training_conv_layout_changes_no_value(name: str) -> None:
    """The baselines' conv stacks run channels_last in training and evaluation alike
    (dava_core.models.encoder.in_conv_layout), so in the precision ``trainer.precision=auto``
    picks here (native bf16, else fp32; emulated bf16 has no LSTM kernel) the
    training outputs and gradients equal the evaluation's bit for bit."""
    from dava_core.training.precision import native_bf16

    torch.manual_seed(0)
    module = build_module(name, joint_dim=J, model={}, image_size=[64, 64])
    g = torch.Generator().manual_seed(3)
    images, joints = torch.rand(B, 4, 3, 64, 64, generator=g), torch.rand(B, 4, J, generator=g)
    results = []
    for training in (True, False):
        module.train(training)
        module.zero_grad()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=native_bf16("cpu")):
            out = module(images, joints)
        (out["joint"].float().square().mean() + out["image_pred"].float().mean()).backward()
        results.append((out["joint"].detach(), out["image_pred"].detach(),
                        [p.grad.clone() for p in module.parameters() if p.grad is not None]))
    (j_t, i_t, g_t), (j_e, i_e, g_e) = results
    assert torch.equal(j_t, j_e) and torch.equal(i_t, i_e)
    assert len(g_t) == len(g_e) > 0 and all(map(torch.equal, g_t, g_e))


@pytest.mark.parametrize("stack", ["encoder", "decoder"])
def test_in_place_activations_change_neither_values_nor_gradients(stack: str) -> None:
    """The conv stacks' LeakyReLUs run in place: bit for bit the out-of-place results."""
    import copy

    from dava_baselines.conv import ConvDecoder, ConvEncoder

    torch.manual_seed(0)
    net = (ConvEncoder(3, [16, 32, 4], 3, [2, 1, 1], final_activation=True) if stack == "encoder"
           else ConvDecoder(4, [32, 16, 3], 3, [1, 1, 2]))
    twin = copy.deepcopy(net)
    for m in twin.modules():
        if isinstance(m, torch.nn.LeakyReLU):
            m.inplace = False
    x = torch.rand(3, 3, S, S) if stack == "encoder" else torch.rand(3, 4, S // 2, S // 2)
    x.requires_grad_(True)
    a, b = net(x), twin(x)
    assert torch.equal(a, b)
    weights = torch.randn_like(a)
    (ga,) = torch.autograd.grad((a * weights).sum(), x)
    (gb,) = torch.autograd.grad((b * weights).sum(), x)
    assert torch.equal(ga, gb)
