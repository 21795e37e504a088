"""The scripted expert as a :class:`dava_core.evaluation.policy.Policy`: the reference column of
Table I.

The expert is *privileged*: it plans from the simulator state (object position, tool pose),
not from the image. The evaluator therefore hands it the envs of the batch through the bind
hook (:class:`dava_core.evaluation.rollout.EnvBoundPolicy`) after every reset;
:meth:`ExpertPolicy.step` then returns, for each trial,
:meth:`dava_sim.expert.ScriptedExpert.next_target` of the frame
just observed, exactly what ``dava_sim.expert.run_episode`` applies when collecting data. Past
the demonstration's length the last target (neutral) is held.

``replan=True`` (the generalisation tests' reference): once a drag's plan is done and the
object rests outside the close range (it was moved back, or the drag fell short), the expert
grasps the tool again, carries it back to its start range (so that the blade's way round
the object is clear) and plans the drag again from the state it sees, up to ``max_replans`` times.
Table I's expert does not re-plan: it is the demonstrator the models learn from.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from dava_sim.env import ToolUseEnv
from dava_sim.expert import ScriptedExpert
from dava_sim.layouts import CLOSE_RANGE
from dava_sim.success import lift_height

JOINT_DIM = 8


class ExpertPolicy:
    """Batched scripted expert. ``noise_seed``: None = nominal demos (the evaluation default);
    an int gives trial ``b`` of a batch the waypoint noise of ``rng(noise_seed + b)``."""

    needs_images = False  # the evaluator may skip rendering the 64x64 model images
    joint_dim = JOINT_DIM

    def __init__(self, noise_seed: int | None = None, replan: bool = False,
                 max_replans: int = 1) -> None:
        self.noise_seed = noise_seed
        self.replan = replan
        self.max_replans = max_replans
        self._replans: list[int] = []
        self._envs: list[ToolUseEnv] = []
        self._experts: list[ScriptedExpert] = []
        self._motion: str | None = None

    def bind(self, envs: Sequence[ToolUseEnv], motion: str) -> None:
        """Plan for the freshly reset ``envs`` (one per trial of the coming batch)."""
        self._envs = list(envs)
        self._motion = motion
        self._experts = [
            ScriptedExpert(env, motion, rng=None if self.noise_seed is None
                           else np.random.default_rng(self.noise_seed + b))
            for b, env in enumerate(self._envs)
        ]
        self._replans = [0] * len(self._envs)

    def reset(self, batch_size: int) -> None:
        if batch_size != len(self._experts):
            raise RuntimeError(f"ExpertPolicy.reset({batch_size}) after bind() of "
                               f"{len(self._experts)} envs: the evaluator binds the envs first")

    def step(self, image: np.ndarray,
             joint: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """image (B,H,W,3) uint8 (unused), joint (B,8) -> targets (B,8) float32, no info."""
        if joint.shape[0] != len(self._experts):
            raise ValueError(f"batch of {joint.shape[0]} joints, bound to {len(self._experts)} "
                             "envs")
        if self.replan and self._motion == "dragging":
            for b, (ex, env) in enumerate(zip(self._experts, self._envs, strict=True)):
                if self._replans[b] < self.max_replans and self._needs_drag(ex, env):
                    ex.replan(env.step_index, ("tool", "park", "drag"))
                    self._replans[b] += 1
        out = np.stack([ex.next_target(env.step_index)[0]
                        for ex, env in zip(self._experts, self._envs, strict=True)])
        return out.astype(np.float32), {}

    @staticmethod
    def _needs_drag(ex: ScriptedExpert, env: ToolUseEnv) -> bool:
        """The drag's plan is done and held (dragging: nothing left to plan), and the object
        rests on the table outside the close range."""
        if not ex.plan_done or env.step_index < ex.length - 1:
            return False
        obj = env.privileged()["object"]
        return not CLOSE_RANGE.contains(float(obj[0]), float(obj[1])) and \
            lift_height(env) < 0.01
