"""Frame centering: the model's input frame minus the mean training frame, times a gain.

The scene is a fixed camera over a fixed table: what varies between demonstrations (where the
bottle and the tool stand, where the arm is) is a few pixels of low contrast against the tan
table, which a 3-layer FCN of [0, 1] frames does not pick out from the 72 training frames. Measured
on the task's own frames (``dava_core.training.learnability.task_frame_check``,
docs/notebook/recipe-search.md):
trained to output the bottle's image position, Active+Layered stays at the mean guess on raw
frames and reads it to ~0.02 with its closest head on the bottle once the mean frame is
subtracted and the residual scaled by 4. The paper does not say how its images were
normalised; this is a choice it leaves open, applied alike to all six models.

The mean frame is a buffer: it is fitted once from the training split
(:meth:`FrameCentering.fit`, called by ``dava_core.training.train.fit_model``) and then
travels in the checkpoint's ``state_dict``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn


class FrameCentering(nn.Module):
    """``(image - mean_frame) * gain``: ``(..., 3, H, W)`` in [0, 1] -> about [-gain, gain]."""

    mean: Tensor

    def __init__(self, image_size: Sequence[int], gain: float) -> None:
        super().__init__()
        h, w = (int(v) for v in image_size)
        if not gain > 0:
            raise ValueError(f"frame centering gain must be > 0, got {gain}")
        self.gain = float(gain)
        self.register_buffer("mean", torch.zeros(3, h, w))

    def fit(self, mean: Tensor) -> None:
        """Set the mean frame ``(3, H, W)`` in [0, 1] (the training split's)."""
        if tuple(mean.shape) != tuple(self.mean.shape):
            raise ValueError(f"mean frame of shape {tuple(mean.shape)}, the model takes "
                             f"{tuple(self.mean.shape)}")
        self.mean.copy_(mean.to(self.mean))

    def forward(self, image: Tensor) -> Tensor:
        if image.shape[-3:] != self.mean.shape:
            raise ValueError(f"images of shape {tuple(image.shape[-3:])}, frame centering was "
                             f"fitted on {tuple(self.mean.shape)}")
        return (image - self.mean.to(image.dtype)) * self.gain

    def extra_repr(self) -> str:
        return f"size={tuple(self.mean.shape[-2:])}, gain={self.gain}"
