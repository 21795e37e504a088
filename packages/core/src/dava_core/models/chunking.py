"""Action chunking with temporal ensembling (beyond the paper; ACT, Zhao et al. 2023).

With ``action_chunk`` k > 1 a model's joint readout predicts, at step t, the commands of steps
t, t+1, ..., t+k-1 (``joint_chunk`` ``(B, T, k, J)``; ``joint`` stays the step-t command). The
joint loss then covers every offset whose step exists. In the closed loop the command applied
at step t averages every prediction made for t: by steps t-k+1 .. t, weighted
``exp(-decay * i)`` with i = 0 the oldest (ACT's convention; decay 0.01 is nearly uniform), so a
single bad step moves the arm only by its share. With k = 1 nothing changes: same parameters,
same outputs, same loss.

Any model takes it through three calls: :func:`split_joint` after its joint readout,
:func:`joint_loss` in its loss, and the policy's :class:`TemporalEnsemble` (automatic when the
step output has ``joint_chunk``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from dava_sim.layouts import MOTIONS
from torch import Tensor

from dava_core.models.masked import masked_mse
from dava_core.models.plain_config import PlainConfig

PLAN_MOTIONS: tuple[str, ...] = MOTIONS  # the plan prior's motions, in this order


def check_chunk(action_chunk: int, chunk_decay: float) -> None:
    """Raise ``ValueError`` unless ``action_chunk`` >= 1 is an integer and ``chunk_decay`` >= 0."""
    if isinstance(action_chunk, bool) or int(action_chunk) != action_chunk or action_chunk < 1:
        raise ValueError(f"action_chunk must be an integer >= 1 (1 = one command per step), "
                         f"got {action_chunk!r}")
    if not float(chunk_decay) >= 0:
        raise ValueError(f"chunk_decay must be >= 0 (0 = a plain mean), got {chunk_decay!r}")


@dataclass(frozen=True)
class CommandReadout(PlainConfig):
    """The joint-command readout's options, the same keys in every model's config (the
    attention family's ``ModelConfig`` and both baselines' configs derive from it).

    joint_residual: the readout predicts the command minus the input joints (both normalised),
        anchoring the output to where the arm is (docs/notebook/recipe-search.md, "joint
        residual"); off: the command itself, as the paper prints it.
    action_chunk: beyond the paper, the readout also predicts the next ``action_chunk - 1``
        commands and the closed loop applies their temporal ensemble (weights
        ``exp(-chunk_decay * i)``, i = 0 the oldest prediction); 1: one command per step.
    plan_prior: beyond the paper, the readout is a residual on a mixture of the motions' mean
        training plans at the current step, the mixture weights being more readout outputs
        (:mod:`dava_core.models.plan_prior`); off: no plan.
    """

    joint_residual: bool = False
    action_chunk: int = 1
    chunk_decay: float = 0.01
    plan_prior: bool = False

    def __post_init__(self) -> None:
        check_chunk(self.action_chunk, self.chunk_decay)
        if self.plan_prior and self.joint_residual:
            raise ValueError("plan_prior and joint_residual both anchor the command (to the "
                             "motions' mean plans, to the input joints): set one of them")

    @property
    def plan_motions(self) -> int:
        """Mixture logits the readout adds for the plan prior (0 without it)."""
        return len(PLAN_MOTIONS) if self.plan_prior else 0

    def readout_size(self, joint_dim: int) -> int:
        """Outputs of the joint readout layer: the chunk's commands, then the plan logits."""
        return joint_dim * self.action_chunk + self.plan_motions

    def split(self, readout: Tensor, joint_dim: int, joint_in: Tensor) -> dict[str, Tensor]:
        """:func:`split_joint` of a readout of :meth:`readout_size` outputs, with the input
        joints ``joint_in`` as the anchor when ``joint_residual`` is on."""
        return split_joint(readout, joint_dim, self.action_chunk,
                           joint_in if self.joint_residual else None, self.plan_motions)


def split_joint(readout: Tensor, joint_dim: int, chunk: int, joint_in: Tensor | None = None,
                plan_motions: int = 0) -> dict[str, Tensor]:
    """``readout`` ``(..., chunk * J + plan_motions)`` -> ``{"joint": (..., J)}`` plus, when
    ``chunk`` > 1, ``"joint_chunk": (..., chunk, J)`` (offset 0 first), and with
    ``plan_motions`` > 0 ``"plan_logits": (..., plan_motions)`` (the last outputs; the plan
    prior, :mod:`dava_core.models.plan_prior`, adds the plans). ``joint_in`` ``(..., J)``
    given: the readout is a residual on it, added to every offset."""
    if plan_motions:
        readout, logits = readout[..., :-plan_motions], readout[..., -plan_motions:]
    chunked = readout.reshape(*readout.shape[:-1], chunk, joint_dim)
    if joint_in is not None:
        chunked = chunked + joint_in.unsqueeze(-2)
    out = {"joint": chunked[..., 0, :]}
    if chunk > 1:
        out["joint_chunk"] = chunked
    if plan_motions:
        out["plan_logits"] = logits
    return out


def chunk_targets(target: Tensor, mask: Tensor, chunk: int) -> tuple[Tensor, Tensor]:
    """``target`` ``(B, T, J)``, ``mask`` ``(B, T)`` -> the commands of steps t .. t+chunk-1
    ``(B, T, chunk, J)`` and where they exist ``(B, T, chunk)`` (step t valid and t+i a valid
    step of the sequence; beyond the end the target is padding and does not count)."""
    b, t, j = target.shape
    pad_t = torch.cat([target, target[:, -1:].expand(b, chunk - 1, j)], 1)
    pad_m = torch.cat([mask, mask.new_zeros(b, chunk - 1)], 1)
    targets = pad_t.unfold(1, chunk, 1).movedim(-1, 2)  # (B, T, chunk, J)
    valid = pad_m.unfold(1, chunk, 1) & mask[..., None]  # (B, T, chunk)
    return targets, valid


def joint_loss(out: dict[str, Tensor], target: Tensor, mask: Tensor) -> dict[str, Tensor]:
    """``loss_joint``: MSE of the step-t command (every model logs it alike); with
    ``joint_chunk`` in ``out`` also ``loss_chunk``, the MSE over every existing offset, which is
    the term a chunked model trains on. Returns the term to train on under ``"train"``."""
    l_joint = masked_mse(out["joint"], target, mask)
    if "joint_chunk" not in out:
        return {"loss_joint": l_joint, "train": l_joint}
    pred = out["joint_chunk"]
    targets, valid = chunk_targets(target, mask, pred.shape[2])
    b, t, k, j = pred.shape
    l_chunk = masked_mse(pred.reshape(b, t * k, j), targets.reshape(b, t * k, j),
                         valid.reshape(b, t * k))
    return {"loss_joint": l_joint, "loss_chunk": l_chunk, "train": l_chunk}


class TemporalEnsemble:
    """The closed loop's command at each step from the chunks predicted so far.

    ``reset(B)``, then per step ``step(chunk (B, k, J)) -> (B, J)``: the weighted mean of the
    predictions made for this step (at most k of them; at step 0 only offset 0 of the first
    chunk), weights ``exp(-decay * i)``, i = 0 the oldest prediction.
    """

    def __init__(self, chunk: int, decay: float = 0.01) -> None:
        check_chunk(chunk, decay)
        self.chunk, self.decay = int(chunk), float(decay)
        self._buffer: Tensor | None = None  # (k, B, k, J): the last k chunks, oldest first
        self._count = 0

    def reset(self) -> None:
        self._buffer, self._count = None, 0

    def step(self, chunk: Tensor) -> Tensor:
        k = self.chunk
        if chunk.shape[1] != k:
            raise ValueError(f"chunk has {chunk.shape[1]} offsets, the ensemble {k}")
        if self._buffer is None:
            self._buffer = chunk.new_zeros(k, *chunk.shape)
        self._buffer = torch.cat([self._buffer[1:], chunk[None]], 0)
        self._count = min(self._count + 1, k)
        n = self._count
        # the chunk predicted `age` steps ago holds this step's command at offset `age`
        ages = torch.arange(n - 1, -1, -1)  # oldest first: n-1 .. 0
        preds = torch.stack([self._buffer[k - 1 - int(a), :, int(a)] for a in ages])  # (n, B, J)
        w = torch.exp(-self.decay * torch.arange(n, dtype=chunk.dtype))
        return (preds * (w / w.sum())[:, None, None]).sum(0)
