"""FCN Attention (deep spatial autoencoder, Finn et al.; Ichiwara's SARNN as in eipl).

"Passive" attention: keypoints come straight from image features through a spatial softmax;
nothing from the motion predictor feeds back into where the model looks::

    k^t, M^t       = SpatialSoftmax(KeyFCN(i_image^t) / temperature)   (B, N, 2), (B, N, h, w)
    F^t            = FeatFCN(i_image^t)                                (B, N, h, w)
    h^t            = LSTM([k^t, i_joint^t], h^{t-1})
    o_joint^{t+1}  = Linear(h^t)                                       (B, J) normalised
    k_pred^{t+1}   = sigmoid(Linear(h^t))                              (B, N, 2) in (0, 1)
    o_image^{t+1}  = sigmoid(ConvT^3(Gauss(k_pred^{t+1}) * F^t))       (B, 3, H, W) in (0, 1)

The image decoder is guided by the *predicted* keypoints: Gaussian heatmaps around them gate
this frame's feature maps (eipl's InverseSpatialSoftmax x im_hid). The loss compares
k_pred^{t+1} with the keypoints of the actual next frame (not detached, as eipl).

Defaults on 64x64: strides (2, 1, 1) give 32x32 maps (eipl uses unpadded stride-1 convs,
58x58, ~3x the compute; 8x8 maps, the proposed model's, would quantise eipl's near-arg-max
keypoints to 8 pixels). Fully convolutional: the parameter count does not depend on the image
size (which must be divisible by prod(strides)).

:meth:`FCNAttention.forward` (teacher forcing) and :meth:`FCNAttention.step` (closed loop)
compute the same function and return::

    joint       (B, J)          the next joint command (normalised)
    image_pred  (B, 3, H, W)    predicted next image in (0, 1)
    coords      (B, N, 2)       keypoints of this image in [0, 1], x = column, y = row
    coord_pred  (B, N, 2)       predicted next keypoints, same convention
    heatmaps    (B, N, h, w)    the spatial-softmax maps M^t (each sums to 1)

(stacked at dim 1 over T by ``forward``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from dava_core.models.chunking import CommandReadout
from dava_core.models.encoder import per_distinct_frame
from dava_core.models.frame import FrameCentering
from dava_core.models.init import keras_init
from torch import Tensor, nn

from dava_baselines.conv import ConvDecoder, ConvEncoder, check_divisible
from dava_baselines.keypoints import gaussian_heatmap, spatial_softmax
from dava_baselines.recurrent import SequenceLSTM, State


@dataclass(frozen=True)
class FCNAttentionConfig(CommandReadout):
    """Layer sizes. Defaults: eipl's SARNN (16/32 filters, temperature 1e-4, heatmap width 0.1)
    with N = 4 keypoints (the proposed model's 4 heads) and a 160-unit LSTM, sized to 135,227
    parameters for 8 joints, more than the proposed active_layered model (120,656).

    conv_filters: hidden channels of both FCNs (key and feature); their last layer has ``heads``
        channels. strides: one per conv layer (1 or 2). heads: number of keypoints N.
    temperature: spatial-softmax temperature. heatmap_size: Gaussian width (normalised units,
        ``exp(-d^2 / heatmap_size)``). rnn_units: LSTM units.
    """

    conv_filters: tuple[int, ...] = (16, 32)
    kernel_size: int = 3
    strides: tuple[int, ...] = (2, 1, 1)
    heads: int = 4
    rnn_units: int = 160
    temperature: float = 1e-4
    heatmap_size: float = 0.1
    # joint_residual, action_chunk, chunk_decay: the command readout (CommandReadout)

    def __post_init__(self) -> None:
        super().__post_init__()
        for key in ("kernel_size", "heads", "rnn_units", "temperature", "heatmap_size"):
            if getattr(self, key) <= 0:
                raise ValueError(f"{key} must be > 0, got {getattr(self, key)}")
        if len(self.strides) != len(self.conv_filters) + 1:
            raise ValueError(f"strides needs {len(self.conv_filters) + 1} entries (conv_filters "
                             f"{self.conv_filters} plus the keypoint layer), got {self.strides}")


class FCNAttention(nn.Module):
    """Key FCN -> spatial-softmax keypoints; feature FCN; LSTM over [keypoints, joint];
    keypoint-guided image decoder."""

    def __init__(self, cfg: FCNAttentionConfig, joint_dim: int,
                 frame: FrameCentering | None = None) -> None:
        super().__init__()
        self.cfg, self.joint_dim = cfg, int(joint_dim)
        self.frame = frame  # input-frame centering (dava_core.models.frame), or None
        n = cfg.heads
        filters = [*cfg.conv_filters, n]
        self.key_fcn = ConvEncoder(3, filters, cfg.kernel_size, cfg.strides,
                                   final_activation=False)  # logits of either sign
        self.feat_fcn = ConvEncoder(3, filters, cfg.kernel_size, cfg.strides,
                                    final_activation=True)
        self.rnn = SequenceLSTM(2 * n + self.joint_dim, cfg.rnn_units)
        self.joint_head = nn.Linear(cfg.rnn_units, cfg.readout_size(self.joint_dim))
        self.point_head = nn.Sequential(nn.Linear(cfg.rnn_units, 2 * n), nn.Sigmoid())
        self.decoder = ConvDecoder(n, [*reversed(cfg.conv_filters), 3], cfg.kernel_size,
                                   list(reversed(cfg.strides)))
        self.apply(keras_init)  # conv / linear; the LSTM initialises itself the same way

    def init_state(self, batch_size: int) -> State:
        """Zero LSTM state on the model's device."""
        return self.rnn.init_state(batch_size)

    def encode(self, image: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``(M, 3, H, W)`` -> keypoints ``(M, N, 2)``, maps ``(M, N, h, w)``, features
        ``(M, N, h, w)``."""
        check_divisible(image.shape[-2:], self.cfg.strides, "fcn_attention")
        if self.frame is not None:
            image = self.frame(image)
        coords, maps = spatial_softmax(self.key_fcn(image), self.cfg.temperature)
        return coords, maps, self.feat_fcn(image)

    def decode(self, h: Tensor, feat: Tensor, joint: Tensor
               ) -> tuple[dict[str, Tensor], Tensor, Tensor]:
        """``h (M, rnn_units)``, this frame's features ``(M, N, h, w)``, the input joints
        ``(M, J)`` -> ``{"joint": next command (M, J)`` (, ``"joint_chunk": (M, k, J)``)},
        next keypoints ``(M, N, 2)``, next image ``(M, 3, H, W)``."""
        coord_pred = self.point_head(h).reshape(h.shape[0], self.cfg.heads, 2)
        heat = gaussian_heatmap(coord_pred, feat.shape[-2], feat.shape[-1],
                                self.cfg.heatmap_size)
        commands = self.cfg.split(self.joint_head(h), self.joint_dim, joint)
        return commands, coord_pred, self.decoder(heat * feat)

    def step(self, image: Tensor, joint: Tensor, state: State) -> tuple[dict[str, Tensor], State]:
        """image ``(B, 3, H, W)`` in [0, 1], joint ``(B, J)`` normalised."""
        coords, maps, feat = self.encode(image)
        h, state = self.rnn.step(torch.cat([coords.flatten(1), joint], -1), state)
        commands, coord_pred, image_pred = self.decode(h, feat, joint)
        return {**commands, "image_pred": image_pred, "coords": coords,
                "coord_pred": coord_pred, "heatmaps": maps}, state

    def forward(self, images: Tensor, joints: Tensor) -> dict[str, Tensor]:
        """images ``(B, T, 3, H, W)`` in [0, 1], joints ``(B, T, J)`` -> dict of ``(B, T, ...)``."""
        return self.forward_from(images, joints, None)[0]

    def forward_from(self, images: Tensor, joints: Tensor, state: State | None
                     ) -> tuple[dict[str, Tensor], State]:
        """:meth:`forward` from ``state`` (None: the initial state), and the state after the
        last step (a window of a longer sequence: dava_core.data.windows)."""
        b, t = images.shape[:2]
        # all B*T frames at once, a frame repeated in time once
        coords, maps, feat = per_distinct_frame(self.encode, images)
        x = torch.cat([coords.reshape(b, t, -1), joints], -1)
        h, last = self.rnn(x, self.init_state(b) if state is None else state)
        commands, coord_pred, image_pred = self.decode(h.flatten(0, 1), feat,
                                                       joints.flatten(0, 1))

        def seq(v: Tensor) -> Tensor:
            return v.reshape(b, t, *v.shape[1:])

        return {**{k: seq(v) for k, v in commands.items()}, "image_pred": seq(image_pred),
                "coords": seq(coords),
                "coord_pred": seq(coord_pred), "heatmaps": seq(maps)}, last
