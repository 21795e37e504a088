"""Vanilla FCN (Ito et al.; Saito et al.; eipl's CNNRNN): the whole image as one feature vector.

::

    f^t            = tanh(Linear(flatten(Conv^3(i_image^t))))             (B, feat_dim)
    h^t            = LSTM([f^t, i_joint^t], h^{t-1})                       (B, rnn_units)
    o_joint^{t+1}  = Linear(h^t)                                           (B, J) normalised
    o_image^{t+1}  = sigmoid(ConvT^3(LeakyReLU(Linear(h^t))))              (B, 3, H, W) in (0, 1)

With the defaults on 64x64 images the conv maps are 32, 16, 8 pixels a side (16 channels
flattened: 1024 values). The flatten ties the weights to the image size (``image_size`` of the
Lightning module; 64x64 when not given).

:meth:`VanillaFCN.forward` (teacher forcing, all B*T frames through the convs in one call) and
:meth:`VanillaFCN.step` (closed loop) compute the same function and return::

    joint       (B, J)          the next joint command (normalised)
    image_pred  (B, 3, H, W)    predicted next image in (0, 1)
    feat        (B, feat_dim)   image feature of this frame, in (-1, 1)

(stacked at dim 1 over T by ``forward``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from dava_core.models.chunking import CommandReadout
from dava_core.models.encoder import per_distinct_frame
from dava_core.models.frame import FrameCentering
from dava_core.models.init import keras_init
from torch import Tensor, nn

from dava_baselines.conv import LEAKY_SLOPE, ConvDecoder, ConvEncoder, check_divisible
from dava_baselines.recurrent import SequenceLSTM, State

DEFAULT_IMAGE_SIZE = (64, 64)


@dataclass(frozen=True)
class VanillaFCNConfig(CommandReadout):
    """Layer sizes. Defaults: eipl's CNNRNN layout (stride-2 convs, a tanh feature vector, a
    50-unit LSTM) sized to 130,905 parameters on 64x64 images and 8 joints, more than the
    proposed active_layered model (120,656).

    conv_filters: channels of each conv layer (stride ``stride``, kernel ``kernel_size``); the
        last is the flattened map's depth. feat_dim: image feature size. rnn_units: LSTM units.
    """

    conv_filters: tuple[int, ...] = (32, 32, 16)
    kernel_size: int = 3
    stride: int = 2
    feat_dim: int = 30
    rnn_units: int = 50
    # joint_residual, action_chunk, chunk_decay: the command readout (CommandReadout)

    def __post_init__(self) -> None:
        super().__post_init__()
        for key in ("kernel_size", "stride", "feat_dim", "rnn_units"):
            if int(getattr(self, key)) <= 0:
                raise ValueError(f"{key} must be > 0, got {getattr(self, key)}")
        if not self.conv_filters or min(self.conv_filters) <= 0:
            raise ValueError(f"conv_filters must be positive, got {self.conv_filters}")


class VanillaFCN(nn.Module):
    """Conv encoder -> feature vector -> LSTM over [feature, joint] -> next joint + next image."""

    def __init__(self, cfg: VanillaFCNConfig, joint_dim: int,
                 image_size: Sequence[int] = DEFAULT_IMAGE_SIZE,
                 frame: FrameCentering | None = None) -> None:
        super().__init__()
        self.cfg, self.joint_dim = cfg, int(joint_dim)
        self.frame = frame  # input-frame centering (dava_core.models.frame), or None
        self.image_size = (int(image_size[0]), int(image_size[1]))
        strides = [cfg.stride] * len(cfg.conv_filters)
        self.map_hw = check_divisible(self.image_size, strides, "vanilla_fcn")
        c = cfg.conv_filters[-1]
        flat = c * self.map_hw[0] * self.map_hw[1]
        self.encoder = ConvEncoder(3, cfg.conv_filters, cfg.kernel_size, strides,
                                   final_activation=True)
        self.to_feat = nn.Sequential(nn.Flatten(), nn.Linear(flat, cfg.feat_dim), nn.Tanh())
        self.rnn = SequenceLSTM(cfg.feat_dim + self.joint_dim, cfg.rnn_units)
        self.joint_head = nn.Linear(cfg.rnn_units, cfg.readout_size(self.joint_dim))
        self.from_state = nn.Sequential(nn.Linear(cfg.rnn_units, flat),
                                        nn.LeakyReLU(LEAKY_SLOPE),
                                        nn.Unflatten(1, (c, *self.map_hw)))
        self.decoder = ConvDecoder(c, [*reversed(cfg.conv_filters[:-1]), 3], cfg.kernel_size,
                                   strides)
        self.apply(keras_init)  # conv / linear; the LSTM initialises itself the same way

    def init_state(self, batch_size: int) -> State:
        """Zero LSTM state on the model's device."""
        return self.rnn.init_state(batch_size)

    def _check_image(self, image: Tensor) -> None:
        if tuple(image.shape[-2:]) != self.image_size:
            raise ValueError(f"vanilla_fcn was built for {self.image_size[0]}x"
                             f"{self.image_size[1]} images, got {tuple(image.shape[-2:])}; "
                             "pass image_size=[H, W] of the dataset when building it")

    def encode(self, image: Tensor) -> Tensor:
        """``(N, 3, H, W)`` in [0, 1] -> ``(N, feat_dim)``."""
        self._check_image(image)
        if self.frame is not None:
            image = self.frame(image)
        return self.to_feat(self.encoder(image))

    def decode(self, h: Tensor, joint: Tensor) -> tuple[dict[str, Tensor], Tensor]:
        """Hidden states ``(N, rnn_units)`` and the input joints ``(N, J)`` -> ``{"joint": next
        command (N, J)`` (, ``"joint_chunk": (N, k, J)``)}, image ``(N, 3, H, W)``."""
        commands = self.cfg.split(self.joint_head(h), self.joint_dim, joint)
        return commands, self.decoder(self.from_state(h))

    def step(self, image: Tensor, joint: Tensor, state: State) -> tuple[dict[str, Tensor], State]:
        """image ``(B, 3, H, W)`` in [0, 1], joint ``(B, J)`` normalised."""
        feat = self.encode(image)
        h, state = self.rnn.step(torch.cat([feat, joint], -1), state)
        commands, image_pred = self.decode(h, joint)
        return {**commands, "image_pred": image_pred, "feat": feat}, state

    def forward(self, images: Tensor, joints: Tensor) -> dict[str, Tensor]:
        """images ``(B, T, 3, H, W)`` in [0, 1], joints ``(B, T, J)`` -> dict of ``(B, T, ...)``."""
        return self.forward_from(images, joints, None)[0]

    def forward_from(self, images: Tensor, joints: Tensor, state: State | None
                     ) -> tuple[dict[str, Tensor], State]:
        """:meth:`forward` from ``state`` (None: the initial state), and the state after the
        last step (a window of a longer sequence: dava_core.data.windows)."""
        b, t = images.shape[:2]
        feat = per_distinct_frame(self.encode, images).reshape(b, t, -1)  # repeats once
        h, last = self.rnn(torch.cat([feat, joints], -1),
                           self.init_state(b) if state is None else state)
        commands, image_pred = self.decode(h.flatten(0, 1), joints.flatten(0, 1))
        return {**{k: v.reshape(b, t, *v.shape[1:]) for k, v in commands.items()},
                "image_pred": image_pred.reshape(b, t, *image_pred.shape[1:]),
                "feat": feat}, last
