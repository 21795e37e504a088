"""A sequence through a model's closed-loop interface, one step at a time.

Every model has two ways to run: the teacher-forced ``model(images, joints)`` that training
uses, and ``model.step(image, joint, state)`` that the closed loop calls once per control step.
They must agree; :func:`step_through` runs the second over a whole sequence so that the two can
be compared (tests/core/test_model.py and the baselines' tests do) or the step path profiled.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor


def step_through(model: torch.nn.Module, images: Tensor, joints: Tensor, state: Any = None
                 ) -> tuple[dict[str, Tensor], Any]:
    """``model.step`` over the T steps of ``images`` ``(B, T, 3, H, W)`` and ``joints``
    ``(B, T, J)`` (inputs as given, nothing fed back), from ``state`` (None: ``init_state(B)``).

    Returns the step outputs stacked on dim 1, the keys and shapes of ``model(images, joints)``,
    and the state after the last step. Gradients flow when the caller has them on."""
    if images.dim() != 5 or joints.dim() != 3 or images.shape[:2] != joints.shape[:2]:
        raise ValueError(f"need images (B, T, 3, H, W) and joints (B, T, J) of one B and T, got "
                         f"{tuple(images.shape)} and {tuple(joints.shape)}")
    if state is None:
        state = model.init_state(images.shape[0])
    steps: list[dict[str, Tensor]] = []
    for t in range(images.shape[1]):
        out, state = model.step(images[:, t], joints[:, t], state)
        steps.append(out)
    return {key: torch.stack([s[key] for s in steps], 1) for key in steps[0]}, state
