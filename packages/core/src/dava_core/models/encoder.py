"""FCN1 / FCN2 of the attention module (paper Section IV-C): 3 conv layers, kernel 3, stride 2.

With 64x64 inputs and padding 1 the maps are 32, 16 then 8 pixels a side (H = W = 8).
FCN1 gives the key K with ``q_dim`` channels per head, FCN2 the feature value V_feat with
``v_dim`` channels per head; the last layer is linear so K.Q and V can take either sign.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

import torch
from torch import Tensor, nn
from torch.utils._pytree import tree_map

Out = TypeVar("Out")

# "zeros" lets the FCN detect the image border, so a head can lock onto a fixed corner
# (constant coordinates); "replicate" gives it no border cue: only image content can be found.
PADDING_MODES = ("zeros", "replicate")


class FCN(nn.Module):
    """``(B, 3, H, W)`` in [0, 1] -> ``(B, out_channels, ~H/s, ~W/s)``, s the product of the
    strides (8 at stride 2). ``stride``: one for every layer, or one per layer."""

    def __init__(
        self,
        out_channels: int,
        hidden: Sequence[int] = (30, 30),
        kernel: int = 3,
        stride: int | Sequence[int] = 2,
        in_channels: int = 3,
        padding_mode: str = "zeros",
    ) -> None:
        super().__init__()
        if padding_mode not in PADDING_MODES:
            raise ValueError(f"padding_mode must be one of {', '.join(PADDING_MODES)}, "
                             f"got {padding_mode!r}")
        layers: list[nn.Module] = []
        chans = [in_channels, *hidden, out_channels]
        strides = [int(stride)] * (len(chans) - 1) if isinstance(stride, int) else list(stride)
        if len(strides) != len(chans) - 1:
            raise ValueError(f"need one stride per conv layer ({len(chans) - 1}), got {strides}")
        for i, (cin, cout, s) in enumerate(zip(chans[:-1], chans[1:], strides, strict=True)):
            layers.append(nn.Conv2d(cin, cout, kernel, s, padding=kernel // 2,
                                    padding_mode=padding_mode))
            if i < len(chans) - 2:
                # LeakyReLU(0.3) as in the lab's models: no dead units on a tiny dataset. In
                # place: the same values and gradients (its backward reads the output's sign),
                # one full-size buffer fewer per layer (4-7% of an FCN's forward + backward)
                layers.append(nn.LeakyReLU(0.3, inplace=True))
        self.net = nn.Sequential(*layers)
        self.out_channels = out_channels

    def forward(self, image: Tensor) -> Tensor:
        return in_conv_layout(self.net, image)


def per_distinct_frame(encode: Callable[[Tensor], Out], frames: Tensor) -> Out:
    """``encode`` over the ``B*T`` frames of ``frames`` (B, T, C, H, W), computed once for each
    run of identical consecutive frames of a sequence and repeated for the rest of the run.

    ``encode`` maps ``(M, C, H, W)`` to a tensor (or a tuple / dict of tensors) with leading
    dim M; the result has leading dim ``B*T`` in the order of ``frames.flatten(0, 1)``. The
    values are exactly those of ``encode(frames.flatten(0, 1))`` (a frame's encoding does not
    depend on the others); gradients are the same sums, added in another order. Why: a
    sequence whose frames stand still (the task-frame checks, held images without pixel
    noise, the padding) would run the convolutions, the most expensive part of an
    update, on the same frame again and again. Comparing the frames costs one pass over them.
    """
    b, t = frames.shape[:2]
    flat = frames.flatten(0, 1)
    if t < 2:
        return encode(flat)
    same = (frames[:, 1:] == frames[:, :-1]).flatten(2).all(-1)  # (B, T-1)
    if not bool(same.any()):
        return encode(flat)
    first = torch.cat([same.new_ones(b, 1), ~same], 1).flatten()  # (B*T,) a run starts here
    run = first.cumsum(0) - 1  # (B*T,) the run each frame belongs to
    return tree_map(lambda out: out.index_select(0, run), encode(flat[first]))


def in_conv_layout(net: nn.Module, x: Tensor) -> Tensor:
    """``net(x)`` for ``x`` (B, C, H, W), with the convolutions run channels_last on a CPU.

    oneDNN's CPU convolutions work in channels_last and copy any other layout in and out at
    every layer: channels_last makes an FCN's forward + backward ~1.5x faster in fp32 and ~1.4x
    under bf16 (benchmarks/bench_conv_layout.py). The layout is the same in training and
    evaluation (``training`` is accepted for the callers and ignored), so a checkpoint's closed
    loop computes exactly what it was trained on. The result is made contiguous again, so what
    reads it sees the layout it always did. :func:`conv_layout` switches the layout off (the
    earlier path, for the benchmarks that compare the two).
    """
    if not _CHANNELS_LAST[0] or x.device.type != "cpu" or x.dim() != 4:
        return net(x)
    return net(x.contiguous(memory_format=torch.channels_last)).contiguous()


_CHANNELS_LAST = [True]


@contextlib.contextmanager
def conv_layout(channels_last: bool) -> Iterator[None]:
    """Within the block, run :func:`in_conv_layout` channels_last (the default) or not."""
    before = _CHANNELS_LAST[0]
    _CHANNELS_LAST[0] = bool(channels_last)
    try:
        yield
    finally:
        _CHANNELS_LAST[0] = before


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bf16 natively (AMX tiles or AVX512-BF16; torch's probes)."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)
