"""``dava-dagger``: training episodes in the states a trained policy puts itself in, labelled by
the scripted expert (one round of DAgger, Ross et al., AISTATS 2011; beyond the paper, which
trains on demonstrations only).

A behaviour-cloned policy sees only the expert's states in training; in closed loop its own
small errors take it to states no demonstration shows, and there it has never been told what
to do (docs/notebook/recipe-search.md, "Where the search stands": the teacher-forced probes improve
while the
closed loop does not). Here the policy drives the arm, and the expert's plan, which is
time-indexed and re-planned at every stage from the scene's true state, is the label:

- at every frame the policy's command ``c`` and the plan's target ``p`` are computed; the arm
  executes ``p + g * share * (c - p)`` on its 7 joints (the gripper follows the plan);
- ``g`` is 1 away from the expert's precise phases (grasp, lift, carry, pull, release:
  ``dava_sim.expert.PRECISE_PHASES``), falls linearly to 0 over the :data:`LOOKAHEAD` frames
  before one and is 0 during it, and rises by at most :data:`GATE_RATE` per frame after it;
  so the policy reaches, transfers and returns, and the expert corrects its reach in the last
  frames before a grasp: the states the policy's own reach leads to, with the way back;
- the episode is kept if the expert still succeeds; otherwise it is redone with half the
  share, up to 4 times.

The written file holds the clean demonstrations of the same collection options (equal to a
file collected without policy-driven episodes) plus ``--policy-demos-per-layout`` K policy-driven
ones per training layout (12K per motion); validation episodes stay clean.

::

    dava-dagger --checkpoint multirun/.../0_active_layered-s0/checkpoints/last.ckpt \\
        --out data/quick_dagger.h5 --jitter 0.03 --demos-per-layout 2 --seed 1 \\
        --policy-demos-per-layout 2

then train with ``data.name=quick_dagger``. Without ``--out`` it writes ``data/dagger.h5``.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch
from dava_sim.collect import PolicyDrive, build_parser, collect, config_from_args
from dava_sim.dataset import DatasetError
from dava_sim.scene import ARM_JOINTS as ARM_JOINT_NAMES

from dava_core.evaluation.policy import CheckpointError, ModelPolicy, load_policy

# The policy drives fully until LOOKAHEAD frames before a precise phase (the expert's DART
# noise stops 8 before: the policy's reach must be seen as close to the grasp as the expert can
# still correct it; 4 frames = 0.4 s), then hands over linearly.
LOOKAHEAD = 4
GATE_RATE = 0.25  # after a precise phase the policy's gate rises at most this much per frame
DEFAULT_OUT = Path("data/dagger.h5")
ARM_JOINTS = len(ARM_JOINT_NAMES)  # the gripper opening (after them) always follows the plan


class PolicyDriven:
    """A :class:`dava_sim.expert.Perturbation` in which ``policy`` drives the arm.

    One instance per episode try: it resets the policy's recurrent state on construction and
    steps the policy once per frame (also while gated off, so that its state follows the whole
    episode as in closed loop).
    """

    def __init__(self, policy: ModelPolicy, share: float) -> None:
        if not 0.0 < share <= 1.0:
            raise ValueError(f"share={share}: the executed fraction of the policy's deviation "
                             "must be in (0, 1]")
        self.policy = policy
        self.share = float(share)
        self.gate = 0.0  # [0, 1]; starts from the plan (frame 0 is the neutral pose for both)
        self.gates: list[float] = []  # the gate of each command (after frame t), [0, 1]
        self.deviation: list[float] = []  # max |executed - plan| over the arm joints [rad]
        policy.reset(1)

    def __call__(self, target: np.ndarray, to_precise: int, obs: Any) -> np.ndarray:
        command, _ = self.policy.step(obs.image[None], obs.joint[None].astype(np.float32))
        self.gate = min(min(to_precise, LOOKAHEAD) / LOOKAHEAD, self.gate + GATE_RATE)
        self.gates.append(self.gate)
        executed = np.asarray(target, np.float64).copy()
        executed[:ARM_JOINTS] += (self.gate * self.share
                                  * (command[0, :ARM_JOINTS] - executed[:ARM_JOINTS]))
        self.deviation.append(float(np.abs(executed - target)[:ARM_JOINTS].max()))
        return executed.astype(np.float32)


def policy_drive(policy: ModelPolicy, share: float) -> PolicyDrive:
    """The factory ``dava_sim.collect.collect`` calls per try: try k executes ``share / 2**k``
    of the policy's deviation."""
    def make(attempt: int) -> PolicyDriven:
        return PolicyDriven(policy, share / 2**attempt)
    return make


def checkpoint_id(path: Path) -> str:
    """``<file name> sha256:<16 hex>``: which checkpoint drove a dataset's episodes."""
    digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
    return f"{Path(path).name} sha256:{digest}"


def main(argv: list[str] | None = None) -> int:
    p = build_parser("dava-dagger", __doc__.split("\n")[0])
    # never dava-collect's default file: a run without --out must not replace the demonstrations
    p.set_defaults(out=DEFAULT_OUT)
    p.add_argument("--checkpoint", type=Path, required=True,
                   help="the trained policy that drives the arm (a last.ckpt)")
    p.add_argument("--policy-demos-per-layout", type=int, default=2,
                   help="policy-driven episodes per training layout (2: 24 per motion)")
    p.add_argument("--policy-share", type=float, default=1.0,
                   help="fraction of the policy's deviation from the plan executed (1.0)")
    p.add_argument("--torch-threads", type=int, default=1)
    a = p.parse_args(argv)
    torch.set_num_threads(a.torch_threads)
    tries: dict[int, int] = {}
    try:
        policy = load_policy(a.checkpoint, device="cpu", joint_dim=8)
        if policy.image_size != (a.image_size, a.image_size):
            raise ValueError(f"checkpoint {a.checkpoint} was trained on {policy.image_size} "
                             f"images, the collection renders {a.image_size}x{a.image_size}; "
                             f"pass --image-size {policy.image_size[0]}")
        cfg = config_from_args(a, policy_demos_per_layout=a.policy_demos_per_layout,
                               policy_share=a.policy_share,
                               policy_source=checkpoint_id(a.checkpoint))
        path = collect(cfg, progress=not a.quiet, skip_existing=a.skip_existing,
                       policy_drive=policy_drive(policy, a.policy_share), tries=tries)
    except (CheckpointError, ValueError, DatasetError, RuntimeError) as exc:
        print(f"dava-dagger: error: {exc}", file=sys.stderr)
        return 2
    told = ", ".join(f"{v} took {k} tries" for k, v in sorted(tries.items())) or "none new"
    print(f"dava-dagger: wrote {path} (policy-driven episodes: {told})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
