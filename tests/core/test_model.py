"""The attention family: shapes, attention invariants, Active vs Passive, forward == step,
fused == reference predictor, masked loss invariance to padding."""

from __future__ import annotations

import pytest
import torch
from dava_core.models.attention import SpatialAttention, position_grid
from dava_core.models.loss import LossConfig, bidirectional_loss
from dava_core.models.model import VARIANTS, ModelConfig, VisuomotorAttentionModel
from dava_core.models.predictor import LayeredPredictor, SinglePredictor
from dava_core.models.stepping import step_through

B, T, S, J = 2, 6, 16, 8
NAMES = list(VARIANTS)


def make(name: str, seed: int = 0, **over) -> VisuomotorAttentionModel:
    torch.manual_seed(seed)
    cfg = ModelConfig.from_dict({**VARIANTS[name].to_dict(), **over})
    return VisuomotorAttentionModel(cfg, J)


def inputs(seed: int = 1, t: int = T) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.rand(B, t, 3, S, S, generator=g), torch.rand(B, t, J, generator=g)


@pytest.mark.parametrize("name", NAMES)
def test_shapes_and_attention_invariants(name: str) -> None:
    model = make(name)
    out = model(*inputs())
    n, v, q = 4, 10, 10
    h = w = S // 8  # three stride-2 convs
    assert out["joint"].shape == (B, T, J)
    assert out["feat_pred"].shape == out["feat"].shape == (B, T, n, v)
    assert out["coord_pred"].shape == out["coords"].shape == (B, T, n, 2)
    assert out["heatmaps"].shape == (B, T, n, h, w)
    assert out["query"].shape == (B, T, n, q)
    torch.testing.assert_close(out["heatmaps"].sum((-1, -2)), torch.ones(B, T, n))
    assert (out["heatmaps"] >= 0).all()
    assert (out["coords"] >= 0).all() and (out["coords"] <= 1).all()


def test_paper_sizes_on_64x64() -> None:
    model = make("active_layered")
    img = torch.rand(1, 3, 64, 64)
    k, v, hw = model.encode(img)
    assert hw == (8, 8) and k.shape == (1, 4, 10, 64) and v.shape == (1, 4, 64, 10)
    mlp = [m.out_features for m in model.query.net if isinstance(m, torch.nn.Linear)]
    assert mlp == [300, 100, 60, 40]
    cells = model.predictor.bank.cells
    assert [cells[c].hidden_size for c in ("feat", "coord", "joint", "shared")] == [30, 30, 30, 20]


def test_per_layer_strides_give_32x32_frames_the_8x8_maps_of_64x64() -> None:
    model = make("active_layered", strides=[2, 2, 1])
    _, _, hw = model.encode(torch.rand(1, 3, 32, 32))
    assert hw == (8, 8)
    assert [m.stride for m in model.fcn_key.net if isinstance(m, torch.nn.Conv2d)] == \
        [(2, 2), (2, 2), (1, 1)]
    # stepping the closed loop on them still reproduces the teacher-forced forward
    model.eval()
    g = torch.Generator().manual_seed(3)
    img, joint = torch.rand(B, T, 3, 32, 32, generator=g), torch.rand(B, T, J, generator=g)
    with torch.no_grad():
        full = model(img, joint)
        stepped, _ = step_through(model, img, joint)
    torch.testing.assert_close(stepped["joint"], full["joint"], rtol=1e-5, atol=1e-5)
    # the plain dict round trip (checkpoints, YAML) keeps them
    assert ModelConfig.from_dict(model.cfg.to_dict()).strides == (2, 2, 1)
    for bad in ([2, 2], [2, 0, 1]):
        with pytest.raises(ValueError, match="strides"):
            make("active_layered", strides=bad)


def test_position_grid_is_pixel_centres_x_col_y_row() -> None:
    g = position_grid(2, 4)
    assert torch.allclose(g[0], torch.tensor([0.125, 0.25]))
    assert torch.allclose(g[3], torch.tensor([0.875, 0.25]))  # row 0, last column
    assert torch.allclose(g[4], torch.tensor([0.125, 0.75]))  # row 1


def test_cosine_attention_bounds_the_logits_and_ignores_scale() -> None:
    """Unbounded, K.Q grows until the heatmap is one-hot; normalised, |logit| <= 1/tau."""
    g = torch.Generator().manual_seed(0)
    n, q, p = 4, 10, 64
    key, value = torch.randn(B, n, q, p, generator=g), torch.randn(B, n, p, 10, generator=g)
    query = torch.randn(B, n, q, generator=g)
    plain = SpatialAttention(n, q, 10, temperature=1.0)
    assert plain(key * 100, value, query * 100, (8, 8)).heatmap.amax(-1).min() > 0.999
    cos = SpatialAttention(n, q, 10, temperature=0.1, normalize=True)
    small = cos(key, value, query, (8, 8))
    big = cos(key * 100, value, query * 100, (8, 8))
    torch.testing.assert_close(small.heatmap, big.heatmap)  # only directions count
    # the sharpest heatmap a logit range of [-10, 10] allows over 64 cells
    bound = torch.tensor(10.0).exp() / (torch.tensor(10.0).exp() + 63 * torch.tensor(-10.0).exp())
    assert (big.heatmap.amax(-1) <= bound + 1e-6).all()
    assert (big.heatmap.amin(-1) > 0).all()  # every cell keeps a gradient


def test_cosine_attention_is_a_model_config_switch() -> None:
    plain, cos = make("active_layered"), make("active_layered", attention_normalize=True,
                                                attention_temperature=0.1)
    assert not plain.attention.normalize and cos.attention.normalize
    # same parameters (same seed), different heatmaps
    for a, b in zip(plain.parameters(), cos.parameters(), strict=True):
        torch.testing.assert_close(a, b)
    assert not torch.allclose(plain(*inputs())["heatmaps"], cos(*inputs())["heatmaps"])


@pytest.mark.parametrize("name", NAMES)
def test_query_norm_fixes_every_heads_query_norm(name: str) -> None:
    """Unbounded, a trained Active MLP's queries reach norms of 50-170 (one-hot heatmaps);
    with ``query_norm`` only the direction is learned, at every step and in both sources."""
    model = make(name, query_norm=3.0)
    img, joint = inputs()
    with torch.no_grad():
        with_big_weights = make(name, query_norm=3.0)
        for p in with_big_weights.query.parameters():
            p.mul_(50.0)  # what lr 3e-3 does to the MLP, at once
        for m in (model, with_big_weights):
            norms = m(img, joint)["query"].norm(dim=-1)  # (B, T, N)
            torch.testing.assert_close(norms, torch.full_like(norms, 3.0))
    free = make(name)
    with torch.no_grad():
        for p in free.query.parameters():
            p.mul_(50.0)
        assert free(img, joint)["query"].norm(dim=-1).min() > 10.0  # unbounded by default
    with pytest.raises(ValueError, match="query_norm must be > 0"):
        make(name, query_norm=0.0)


@pytest.mark.parametrize("name", NAMES)
def test_tanh_values_bound_the_attended_features(name: str) -> None:
    """Linear values grow with FCN2's weights (a_feat ~10-40 after training); ``tanh`` keeps
    every a_feat in [-1, 1] whatever the weights, and leaves the heatmaps unchanged."""
    img, joint = inputs()
    linear, bounded = make(name), make(name, value_activation="tanh")  # same seed and weights
    with torch.no_grad():
        for m in (linear, bounded):
            for p in m.fcn_value.parameters():
                p.mul_(30.0)
        lin, tan = linear(img, joint), bounded(img, joint)
    assert lin["feat"].abs().max() > 2.0
    assert tan["feat"].abs().max() <= 1.0 + 1e-5  # a convex combination of values in [-1, 1]
    torch.testing.assert_close(tan["heatmaps"][:, 0], lin["heatmaps"][:, 0])  # same keys, query
    assert make(name).cfg.value_activation == "linear"  # as printed by default
    with pytest.raises(ValueError, match="value_activation must be one of linear, tanh"):
        make(name, value_activation="relu")


@pytest.mark.parametrize("name", NAMES)
def test_joint_residual_anchors_the_command_to_the_input_joints(name: str) -> None:
    """With ``joint_residual`` the readout is the command minus the input joints: the same
    weights give exactly ``input + readout``, and a zero readout holds the arm where it is."""
    img, joint = inputs()
    plain, residual = make(name), make(name, joint_residual=True)  # same seed: same weights
    with torch.no_grad():
        torch.testing.assert_close(residual(img, joint)["joint"],
                                   plain(img, joint)["joint"] + joint)
        for p in (residual.predictor.out_joint if hasattr(residual.predictor, "out_joint")
                  else residual.predictor.out).parameters():
            p.zero_()
        held = residual(img, joint)["joint"]
    torch.testing.assert_close(held, joint)
    assert not make(name).cfg.joint_residual  # off by default: the readout as printed


@pytest.mark.parametrize("name", NAMES)
def test_query_depends_on_shared_state_only_when_active(name: str) -> None:
    model = make(name)
    img, joint = inputs(t=1)
    state0 = model.init_state(B)
    h, c = state0
    h2 = h.clone()
    sl = model.predictor.bank.offset[model.predictor.query_cell]
    width = model.predictor.query_state_dim
    h2[:, sl:sl + width] = torch.randn(B, width) * 3  # a different h_shared (or h)
    with torch.no_grad():
        out0, _ = model.step(img[:, 0], joint[:, 0], state0)
        out1, _ = model.step(img[:, 0], joint[:, 0], (h2, c))
    dq = (out0["query"] - out1["query"]).abs().max()
    dc = (out0["coords"] - out1["coords"]).abs().max()
    if name.startswith("active"):
        assert dq > 1e-3 and dc > 1e-5
    else:
        assert dq == 0 and dc == 0


@pytest.mark.parametrize("residual", [False, True])
@pytest.mark.parametrize("name", NAMES)
def test_closed_loop_step_reproduces_teacher_forced_forward(name: str, residual: bool) -> None:
    model = make(name, joint_residual=residual).eval()
    img, joint = inputs()
    with torch.no_grad():
        full = model(img, joint)
        stepped, _ = step_through(model, img, joint)
    assert stepped.keys() == full.keys()
    for key, value in full.items():
        torch.testing.assert_close(stepped[key], value, rtol=1e-5, atol=1e-5, msg=key)


@pytest.mark.parametrize("shared_input", ["previous", "current"])
def test_fused_layered_step_equals_equations(shared_input: str) -> None:
    torch.manual_seed(0)
    for pred in (LayeredPredictor(40, 8, J, shared_input=shared_input), SinglePredictor(40, 8, J)):
        bank = pred.bank
        fused = bank.fused()
        s1 = s2 = pred.init_state(B, torch.zeros(1))
        for _ in range(4):
            f, c, j = torch.randn(B, 40), torch.rand(B, 8), torch.rand(B, J)
            s1 = bank.step(f, c, bank.project_joint(j, fused), s1, fused)
            s2 = bank.step_reference(f, c, j, s2)
            torch.testing.assert_close(s1, s2, rtol=1e-5, atol=1e-5)


def test_layered_shared_lstm_reads_previous_modal_state() -> None:
    """Eq. 5: h_shared^t depends on h_modal^{t-1}, so the first input cannot reach it."""
    torch.manual_seed(0)
    pred = LayeredPredictor(40, 8, J)
    st = pred.init_state(1, torch.zeros(1))
    a = pred.bank.step_reference(torch.randn(1, 40), torch.rand(1, 8), torch.rand(1, J), st)
    b = pred.bank.step_reference(torch.randn(1, 40), torch.rand(1, 8), torch.rand(1, J), st)
    assert torch.equal(pred.query_input(a), pred.query_input(b))
    assert not torch.equal(a[0][:, :90], b[0][:, :90])


def _loss_and_grads(model, img, joint, mask, cfg=None):
    cfg = cfg or LossConfig(neutral_weight=0.1)
    model.zero_grad()
    out = model(img, joint)
    neutral = torch.zeros_like(mask)
    neutral[:, :2] = True
    losses = bidirectional_loss(out, joint, mask, cfg, neutral & mask)
    losses["loss"].backward()
    return losses, {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("name", ["active_layered", "passive_single"])
def test_padded_steps_change_neither_loss_nor_gradients(name: str) -> None:
    model = make(name)
    img, joint = inputs(t=T)
    mask = torch.ones(B, T, dtype=torch.bool)
    ref_l, ref_g = _loss_and_grads(model, img, joint, mask)
    # the same episodes padded with 4 garbage steps
    g = torch.Generator().manual_seed(7)
    img_p = torch.cat([img, torch.rand(B, 4, 3, S, S, generator=g)], 1)
    joint_p = torch.cat([joint, torch.randn(B, 4, J, generator=g) * 10], 1)
    mask_p = torch.cat([mask, torch.zeros(B, 4, dtype=torch.bool)], 1)
    pad_l, pad_g = _loss_and_grads(model, img_p, joint_p, mask_p)
    for k in ref_l:
        torch.testing.assert_close(pad_l[k], ref_l[k], rtol=1e-6, atol=1e-7, msg=k)
    assert ref_g.keys() == pad_g.keys()
    for k in ref_g:
        torch.testing.assert_close(pad_g[k], ref_g[k], rtol=1e-4, atol=1e-7, msg=k)


def test_stop_target_grad_switch() -> None:
    model = make("active_layered")
    img, joint = inputs()
    mask = torch.ones(B, T, dtype=torch.bool)

    def feat_grad(stop: bool) -> torch.Tensor:
        model.zero_grad()
        out = model(img, joint)
        cfg = LossConfig(alpha_feat=1.0, alpha_coord=0.0, alpha_joint=0.0, stop_target_grad=stop)
        bidirectional_loss(out, joint, mask, cfg)["loss"].backward()
        return model.fcn_value.net[-1].weight.grad.clone()

    both, stopped = feat_grad(False), feat_grad(True)
    assert both.abs().sum() > 0 and stopped.abs().sum() > 0  # predictions side still flows
    assert not torch.allclose(both, stopped)


def test_config_rejects_unknown_keys_and_values() -> None:
    with pytest.raises(ValueError, match="unknown model config key"):
        ModelConfig.from_dict({"heads": 4, "nope": 1})
    with pytest.raises(ValueError, match="query must be"):
        ModelConfig(query="sideways")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown loss config key"):
        LossConfig.from_dict({"alpha": 1})


def _outputs_and_grads(model: torch.nn.Module, images: torch.Tensor, joints: torch.Tensor,
                       training: bool, bf16: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The model's joint output and parameter gradients (fp32, or under bf16 autocast)."""
    model.train(training)
    model.zero_grad()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        out = model(images, joints)["joint"]
    out.float().square().mean().backward()
    return out.detach(), [p.grad.clone() for p in model.parameters() if p.grad is not None]


@pytest.mark.parametrize("bf16", [False, True], ids=["fp32", "bf16"])
@pytest.mark.parametrize("name", NAMES)
def test_training_and_evaluation_run_the_same_conv_layout(name: str, bf16: bool) -> None:
    """The FCNs run channels_last (dava_core.models.encoder.in_conv_layout: ~1.5x faster on a
    CPU) in training and in evaluation alike, so the closed loop computes bit for bit what the
    weights were trained on; the convolutions do see channels_last inputs."""
    model = make(name)
    layouts: list[bool] = []
    model.fcn_key.net[0].register_forward_pre_hook(
        lambda _m, args: layouts.append(args[0].is_contiguous(memory_format=torch.channels_last)))
    g = torch.Generator().manual_seed(3)
    images, joints = torch.rand(B, 4, 3, 64, 64, generator=g), torch.rand(B, 4, J, generator=g)
    out_train, grads_train = _outputs_and_grads(model, images, joints, True, bf16)
    out_eval, grads_eval = _outputs_and_grads(model, images, joints, False, bf16)
    assert layouts == [True, True]
    assert torch.equal(out_train, out_eval)
    assert len(grads_train) == len(grads_eval) > 0
    assert all(torch.equal(a, b) for a, b in zip(grads_train, grads_eval, strict=True))


def _out_of_place_copy(net: torch.nn.Module) -> torch.nn.Module:
    import copy

    twin = copy.deepcopy(net)
    for m in twin.modules():
        if isinstance(m, torch.nn.LeakyReLU):
            m.inplace = False
    return twin


def test_in_place_activations_change_neither_values_nor_gradients() -> None:
    """The FCN's LeakyReLUs run in place: bit for bit the outputs and gradients of the
    out-of-place ones."""
    from dava_core.models.encoder import FCN

    torch.manual_seed(0)
    fcn = FCN(40)
    assert all(m.inplace for m in fcn.modules() if isinstance(m, torch.nn.LeakyReLU))
    twin = _out_of_place_copy(fcn)
    x = torch.rand(6, 3, S, S)
    a, b = fcn(x), twin(x)
    assert torch.equal(a, b)
    weights = torch.randn_like(a)
    (a * weights).sum().backward()
    (b * weights).sum().backward()
    for p, q in zip(fcn.parameters(), twin.parameters(), strict=True):
        assert torch.equal(p.grad, q.grad)


def test_step_through_names_mismatched_inputs() -> None:
    img, joint = inputs()
    with pytest.raises(ValueError, match=r"images \(B, T, 3, H, W\)"):
        step_through(make("active_layered"), img[:, :3], joint)
