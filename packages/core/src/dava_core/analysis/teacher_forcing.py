"""One teacher-forced pass of a trained module over one episode's raw frames and joints: the
shared first step of the attention, onset and grasp-precision probes."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from dava_core.data.normalize import Normalizer


@torch.no_grad()
def teacher_forced(module: torch.nn.Module, image: np.ndarray, joint: np.ndarray
                   ) -> dict[str, Tensor]:
    """``module.model``'s outputs for one sequence, batch dimension dropped (``(T, ...)``).

    ``image`` uint8 ``(T, H, W, 3)``, ``joint`` raw ``(T, J)``; normalised with the module's own
    normaliser and run on its device, in eval mode (the caller restores training mode)."""
    module.eval()
    norm: Normalizer = module.normalizer  # type: ignore[assignment]
    dev = next(module.parameters()).device
    img, jn = norm.model_inputs(image, joint)
    out = module.model(img.unsqueeze(0).to(dev), jn.unsqueeze(0).to(dev))
    return {k: v[0] for k, v in out.items()}
