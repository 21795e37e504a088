"""Convolutional encoder / mirrored decoder stacks shared by the two baselines.

Every layer uses ``padding = kernel // 2`` so a stride-1 layer keeps the map size and a stride-2
layer halves it; :class:`ConvDecoder` mirrors this exactly with transposed convolutions
(``output_padding = stride - 1``), so an ``H x W`` image encoded with strides ``s`` decodes back
to ``H x W`` whenever ``H`` and ``W`` are divisible by ``prod(s)`` (checked by
:func:`check_divisible`). Hidden activations are LeakyReLU(0.3), as in dava_core's FCN and eipl.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from dava_core.models.encoder import in_conv_layout
from torch import Tensor, nn

LEAKY_SLOPE = 0.3


def check_divisible(image_size: Sequence[int], strides: Sequence[int], what: str
                    ) -> tuple[int, int]:
    """``(h, w)`` of the encoder's output map; ``ValueError`` if ``image_size`` does not fit."""
    h, w = (int(v) for v in image_size)
    total = math.prod(int(s) for s in strides)
    if h % total or w % total:
        raise ValueError(f"{what}: image size {h}x{w} must be divisible by the product of the "
                         f"conv strides {tuple(strides)} (= {total}) so the image decoder "
                         "reproduces it; change the strides or the image size")
    return h // total, w // total


def _check(filters: Sequence[int], strides: Sequence[int], kernel: int) -> None:
    if len(filters) != len(strides) or not filters:
        raise ValueError(f"need one stride per conv layer, got filters {tuple(filters)} and "
                         f"strides {tuple(strides)}")
    if kernel % 2 != 1:
        raise ValueError(f"kernel_size must be odd (same padding), got {kernel}")
    if any(int(s) not in (1, 2) for s in strides):
        raise ValueError(f"strides must be 1 or 2, got {tuple(strides)}")


class ConvEncoder(nn.Module):
    """``(B, in_channels, H, W)`` -> ``(B, filters[-1], H / prod(strides), W / prod(strides))``.

    ``final_activation``: LeakyReLU after the last layer too (False: a linear last layer, e.g.
    for spatial-softmax logits that may take either sign).
    """

    def __init__(self, in_channels: int, filters: Sequence[int], kernel: int,
                 strides: Sequence[int], final_activation: bool) -> None:
        super().__init__()
        _check(filters, strides, kernel)
        layers: list[nn.Module] = []
        chans = [in_channels, *filters]
        for i, (cin, cout, s) in enumerate(zip(chans[:-1], chans[1:], strides, strict=True)):
            layers.append(nn.Conv2d(cin, cout, kernel, int(s), padding=kernel // 2))
            if final_activation or i < len(filters) - 1:
                layers.append(nn.LeakyReLU(LEAKY_SLOPE, inplace=True))  # as dava_core's FCN
        self.net = nn.Sequential(*layers)
        self.out_channels = int(filters[-1])

    def forward(self, x: Tensor) -> Tensor:
        return in_conv_layout(self.net, x)


class ConvDecoder(nn.Module):
    """Transposed-conv mirror: ``(B, in_channels, h, w)`` -> ``(B, filters[-1], h*prod(strides),
    w*prod(strides))`` through a sigmoid, i.e. in (0, 1): the range of the dataset's images."""

    def __init__(self, in_channels: int, filters: Sequence[int], kernel: int,
                 strides: Sequence[int]) -> None:
        super().__init__()
        _check(filters, strides, kernel)
        layers: list[nn.Module] = []
        chans = [in_channels, *filters]
        for i, (cin, cout, s) in enumerate(zip(chans[:-1], chans[1:], strides, strict=True)):
            s = int(s)
            layers.append(nn.ConvTranspose2d(cin, cout, kernel, s, padding=kernel // 2,
                                             output_padding=s - 1))
            layers.append(nn.LeakyReLU(LEAKY_SLOPE, inplace=True) if i < len(filters) - 1
                          else nn.Sigmoid())
        self.net = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        return in_conv_layout(self.net, x)
