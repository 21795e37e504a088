"""FCN1 / FCN2 of the attention module (paper Section IV-C): 3 conv layers, kernel 3, stride 2.

With 64x64 inputs and padding 1 the maps are 32, 16 then 8 pixels a side (H = W = 8).
FCN1 gives the key K with ``q_dim`` channels per head, FCN2 the feature value V_feat with
``v_dim`` channels per head; the last layer is linear so K.Q and V can take either sign.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
from torch import Tensor, nn

# "zeros" lets the FCN detect the image border, so a head can lock onto a fixed corner
# (constant coordinates); "replicate" gives it no border cue: only image content can be found.
PADDING_MODES = ("zeros", "replicate")


class FCN(nn.Module):
    """``(B, 3, H, W)`` in [0, 1] -> ``(B, out_channels, ~H/8, ~W/8)``."""

    def __init__(
        self,
        out_channels: int,
        hidden: Sequence[int] = (30, 30),
        kernel: int = 3,
        stride: int = 2,
        in_channels: int = 3,
        padding_mode: str = "zeros",
    ) -> None:
        super().__init__()
        if padding_mode not in PADDING_MODES:
            raise ValueError(f"padding_mode must be one of {', '.join(PADDING_MODES)}, "
                             f"got {padding_mode!r}")
        layers: list[nn.Module] = []
        chans = [in_channels, *hidden, out_channels]
        for i, (cin, cout) in enumerate(zip(chans[:-1], chans[1:], strict=True)):
            layers.append(nn.Conv2d(cin, cout, kernel, stride, padding=kernel // 2,
                                    padding_mode=padding_mode))
            if i < len(chans) - 2:
                # LeakyReLU(0.3) as in the lab's models: no dead units on a tiny dataset.
                layers.append(nn.LeakyReLU(0.3))
        self.net = nn.Sequential(*layers)
        self.out_channels = out_channels

    def forward(self, image: Tensor) -> Tensor:
        return in_conv_layout(self.net, image, self.training)


def in_conv_layout(net: nn.Module, x: Tensor, training: bool) -> Tensor:
    """``net(x)`` for ``x`` (B, C, H, W), in the memory layout the convolutions should run in.

    Training under bf16 autocast on a CPU with native bf16 (AMX, AVX512-BF16): ``x`` made
    channels_last and the result contiguous again (what reads it then sees the layout it always
    did). oneDNN's convolutions work in channels_last and copy any other layout in and out at
    every layer; there the values are bit for bit the same and a forward + backward of an FCN is
    ~40% faster (benchmarks/bench_conv_layout.py). Everywhere else (evaluation, fp32 training,
    emulated bf16): untouched, since there a change of layout changes the last bits (measured on
    an AVX2 EPYC: up to 2.5e-3 of a gradient's norm through FCN Attention's spatial softmax),
    and the trained weights would depend on the layout.
    """
    if not (training and torch.is_autocast_enabled("cpu")
            and torch.get_autocast_dtype("cpu") == torch.bfloat16 and cpu_has_native_bf16()):
        return net(x)
    return net(x.contiguous(memory_format=torch.channels_last)).contiguous()


@functools.cache
def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bf16 natively (AMX tiles or AVX512-BF16; torch's probes)."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)
