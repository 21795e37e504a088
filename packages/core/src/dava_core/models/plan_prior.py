"""The plan prior: the command as a residual on a mixture of the motions' mean plans.

Beyond the paper (``model.plan_prior``, off by default; any of the six models). The blind
reference, each motion's mean training command sequence replayed open loop, succeeds on about
half the layouts while the trained models, which must build every command from nothing, fall
below it (docs/models.md). With the prior a model predicts, at step t,

    command_t = sum_m w_m(t) * plan_m[t] + r_t,      w(t) = softmax(logits_t) over the motions

where ``plan_m`` is motion m's mean training command sequence (normalised units, held at its
last command past its end), and ``logits_t`` and the residual ``r_t`` are the model's own
readout (the readout grows by one output per motion: ``CommandReadout.plan_motions``). The
weights are learned from the joint loss alone: nothing tells the model the motion, which it
must still read from the image, as the paper's models do. The plans are buffers fitted once
from the training split (:meth:`PlanPrior.fit`, called by ``fit_model``) and travel in the
checkpoint.

:class:`PlanPrior` wraps a model of the StepModel protocol and keeps the step index in the
recurrent state, so teacher forcing, windows of time (truncated BPTT) and the closed loop all
index the plans alike. Every other attribute is the wrapped model's.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from dava_sim.expert import EPISODE_LENGTH
from torch import Tensor, nn

from dava_core.models.chunking import PLAN_MOTIONS

PLAN_STEPS = max(EPISODE_LENGTH.values())  # the longest demonstration; later steps hold the last

PriorState = tuple[Any, Tensor]  # (the wrapped model's state, the step index: int64 0-dim)


class PlanPrior(nn.Module):
    """``inner`` (a StepModel whose outputs carry ``plan_logits`` ``(..., M)``) with its
    ``joint`` (and ``joint_chunk``) made residuals on the weighted plans at each step."""

    plans: Tensor  # (M, PLAN_STEPS, J) normalised

    def __init__(self, inner: nn.Module, joint_dim: int) -> None:
        super().__init__()
        self.inner = inner
        self.register_buffer("plans", torch.zeros(len(PLAN_MOTIONS), PLAN_STEPS, joint_dim))

    def __getattr__(self, name: str) -> Any:
        try:  # this module's own parameters, buffers and submodules
            return super().__getattr__(name)
        except AttributeError:
            return getattr(self._modules["inner"], name)

    def fit(self, plans: Mapping[str, Tensor]) -> None:
        """Set the plans: ``{motion: (T, J)}`` in the model's normalised units (T <=
        ``PLAN_STEPS``; held at the last command after T). Every motion of ``PLAN_MOTIONS``
        must be given: a training split without one leaves its plan undefined."""
        missing = [m for m in PLAN_MOTIONS if m not in plans]
        unknown = sorted(set(plans) - set(PLAN_MOTIONS))
        if missing or unknown:
            raise ValueError(f"plan prior: plans for {', '.join(PLAN_MOTIONS)} are needed; "
                             f"missing {missing or 'none'}, unknown {unknown or 'none'} (the "
                             "training split must hold every motion, or set "
                             "model.plan_prior=false)")
        j = self.plans.shape[-1]
        for i, motion in enumerate(PLAN_MOTIONS):
            plan = torch.as_tensor(plans[motion], dtype=self.plans.dtype)
            if plan.dim() != 2 or plan.shape[1] != j or not 1 <= plan.shape[0] <= PLAN_STEPS:
                raise ValueError(f"plan prior: the {motion} plan has shape {tuple(plan.shape)}, "
                                 f"expected (T, {j}) with 1 <= T <= {PLAN_STEPS}")
            held = plan[-1:].expand(PLAN_STEPS - plan.shape[0], j)
            self.plans[i].copy_(torch.cat([plan, held], 0))

    def prior(self, steps: Tensor, weights: Tensor) -> Tensor:
        """The weighted plans: ``steps`` int ``(T,)`` or ``(T, k)``, ``weights`` ``(B, T, M)``
        -> ``(B, T, J)`` or ``(B, T, k, J)``."""
        at = self.plans[:, steps.clamp(max=PLAN_STEPS - 1)].to(weights.dtype)  # (M, T, [k,] J)
        if steps.dim() == 1:
            return torch.einsum("btm,mtj->btj", weights, at)
        return torch.einsum("btm,mtkj->btkj", weights, at)

    def _compose(self, out: dict[str, Tensor], t0: Tensor, steps: int) -> dict[str, Tensor]:
        """``out`` of ``steps`` time steps from step ``t0``, time on dim 1."""
        out = dict(out)
        weights = torch.softmax(out.pop("plan_logits"), -1)
        t = t0 + torch.arange(steps, device=weights.device)
        if "joint_chunk" in out:
            k = out["joint_chunk"].shape[2]
            offsets = t[:, None] + torch.arange(k, device=t.device)
            out["joint_chunk"] = out["joint_chunk"] + self.prior(offsets, weights)
            out["joint"] = out["joint_chunk"][:, :, 0]
        else:
            out["joint"] = out["joint"] + self.prior(t, weights)
        out["plan_weights"] = weights
        return out

    def init_state(self, batch_size: int) -> PriorState:
        return self.inner.init_state(batch_size), torch.zeros((), dtype=torch.long,
                                                              device=self.plans.device)

    def step(self, image: Tensor, joint: Tensor, state: PriorState
             ) -> tuple[dict[str, Tensor], PriorState]:
        inner_state, t = state
        out, inner_state = self.inner.step(image, joint, inner_state)
        timed = {k: v.unsqueeze(1) for k, v in out.items()}
        composed = self._compose(timed, t, 1)
        return {k: v.squeeze(1) for k, v in composed.items()}, (inner_state, t + 1)

    def forward(self, images: Tensor, joints: Tensor) -> dict[str, Tensor]:
        return self.forward_from(images, joints, None)[0]

    def forward_from(self, images: Tensor, joints: Tensor, state: PriorState | None
                     ) -> tuple[dict[str, Tensor], PriorState]:
        """Teacher forcing over ``(B, T, ...)`` from ``state`` (None: step 0, the initial
        state), the plans indexed from the state's step on."""
        if state is None:
            inner_state, t0 = None, torch.zeros((), dtype=torch.long, device=self.plans.device)
        else:
            inner_state, t0 = state
        out, inner_state = self.inner.forward_from(images, joints, inner_state)
        steps = images.shape[1]
        return self._compose(out, t0, steps), (inner_state, t0 + steps)
