"""A frame repeated in time is encoded once (dava_core.models.encoder.per_distinct_frame): the
same values and gradients as encoding every frame, for the helper and for every Table I model."""

from __future__ import annotations

import pytest
import torch
from dava_core.models.encoder import per_distinct_frame
from dava_core.models.registry import build_module, table_models
from dava_core.models.stepping import step_through

B, T, S, J = 2, 7, 16, 8


def held_frames(seed: int = 1) -> torch.Tensor:
    """(B, T, 3, S, S): sequence 0 holds its first frame over steps 0-2 and its last over 5-6,
    sequence 1 is all distinct; 4 + 7 = 11 distinct frames of 14."""
    g = torch.Generator().manual_seed(seed)
    img = torch.rand(B, T, 3, S, S, generator=g)
    img[0, 1:3] = img[0, 0]
    img[0, 6] = img[0, 5]
    return img


def test_each_run_of_a_repeated_frame_is_encoded_once() -> None:
    img = held_frames()
    seen: list[int] = []
    weight = torch.randn(5, 3 * S * S, dtype=torch.float64, requires_grad=True)

    def encode(flat: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        seen.append(flat.shape[0])
        y = flat.flatten(1).double() @ weight.T
        return y, {"sq": y ** 2}

    y, d = per_distinct_frame(encode, img)
    ref_y, ref_d = encode(img.flatten(0, 1))
    assert seen == [11, B * T]
    assert torch.equal(y, ref_y) and torch.equal(d["sq"], ref_d["sq"])
    (g,) = torch.autograd.grad((y * torch.arange(y.numel()).reshape(y.shape)).sum(), weight)
    (ref_g,) = torch.autograd.grad((ref_y * torch.arange(y.numel()).reshape(y.shape)).sum(),
                                   weight)
    torch.testing.assert_close(g, ref_g)


def test_distinct_frames_and_single_steps_go_straight_through() -> None:
    img = torch.rand(B, T, 3, S, S)
    seen: list[int] = []

    def encode(flat: torch.Tensor) -> torch.Tensor:
        seen.append(flat.shape[0])
        return flat.mean((1, 2, 3))

    assert torch.equal(per_distinct_frame(encode, img), img.flatten(0, 1).mean((1, 2, 3)))
    per_distinct_frame(encode, img[:, :1])
    assert seen == [B * T, B]


@pytest.mark.parametrize("name", table_models())
def test_teacher_forcing_on_held_frames_equals_the_closed_loop(name: str) -> None:
    """The forward over held frames (encoded once per run) gives the outputs and the gradients
    of the closed-loop steps (each frame encoded on its own)."""
    torch.manual_seed(0)
    module = build_module(name, joint_dim=J, image_size=[S, S])
    model = module.model.train()
    img = held_frames()
    joint = torch.rand(B, T, J, generator=torch.Generator().manual_seed(2))
    params = [p for p in model.parameters() if p.requires_grad]

    full = model(img, joint)
    stacked = step_through(model, img, joint)[0]["joint"]
    torch.testing.assert_close(full["joint"], stacked, rtol=1e-5, atol=1e-5)
    grads = torch.autograd.grad(full["joint"].square().sum(), params, allow_unused=True)
    ref = torch.autograd.grad(stacked.square().sum(), params, allow_unused=True)
    for p, g, r in zip(params, grads, ref, strict=True):
        if r is None:
            assert g is None
        else:
            torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-6, msg=f"{name}: {p.shape}")
