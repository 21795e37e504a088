"""Where two motions' training labels disagree on the same input: the tail hold after a motion
that is the first part of another.

A dragging demonstration is the first half of a consecutive one: the same start, the same drag,
and at its end the same state (the neutral pose, the bottle in the close range, the same image).
The tail hold (``data.augment.tail_hold_steps``) continues every training sequence at its final
command, so over those steps a dragging sequence is labelled "stay at rest" while every
consecutive sequence, from the same state and image, is labelled "reach for the bottle". The
motion is not an input, so no model can tell the two apart there: a fit averages them and the
pick after a drag falls short. ``data.augment.tail_hold_skip=[dragging]`` removes the clash.

:func:`tail_clash` measures it from the dataset alone, in seconds::

    python -m dava_core.analysis.label_clash data/quick.h5
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ARM_JOINTS = 7  # the joint vector is 7 arm angles [rad] + the gripper opening [m]


@dataclass(frozen=True)
class TailClash:
    """``prefix``'s tail-hold label against ``longer``'s labels over the same steps.

    ``start_gap``: the largest per-joint gap [rad] between the two motions' mean observed joints
    at the prefix's last step (about 0: the same state). ``distance``: (steps,) the median over
    ``longer``'s episodes of the arm-command distance [rad] between its command and the prefix's
    mean held command, at steps L, L+1, ... (L = the prefix's length). ``typical_step``: the
    median arm-command change per step over the prefix's demonstrations [rad]."""

    prefix: str
    longer: str
    length: int
    start_gap: float
    distance: np.ndarray
    typical_step: float

    def lines(self) -> list[str]:
        out = [f"{self.prefix} (length {self.length}) against the first {self.length} steps of "
               f"{self.longer}: largest joint gap at step {self.length - 1} "
               f"{self.start_gap:.3f} rad; a {self.prefix} step moves the arm command "
               f"{self.typical_step:.3f} rad (median)",
               f"{'step':>6} {'|command - held rest| rad':>26} {'in typical steps':>17}"]
        for k, d in enumerate(self.distance):
            out.append(f"{self.length + k:>6} {d:>26.3f} {d / self.typical_step:>17.1f}")
        return out


def tail_clash(episodes: Sequence, prefix: str = "dragging", longer: str = "consecutive",
               steps: int = 12, arm: int = ARM_JOINTS) -> TailClash:
    """Compare ``prefix``'s held final command with ``longer``'s commands over ``steps`` steps
    after the prefix's length. ``episodes``: :class:`dava_sim.dataset.Episode` (``motion``,
    ``joint`` and ``action`` (T, J))."""
    first = [e for e in episodes if e.motion == prefix]
    second = [e for e in episodes if e.motion == longer]
    for name, eps in ((prefix, first), (longer, second)):
        if not eps:
            raise ValueError(f"no {name!r} episodes; motions here: "
                             f"{sorted({e.motion for e in episodes})}")
    lengths = {e.length for e in first}
    if len(lengths) != 1:
        raise ValueError(f"{prefix!r} episodes differ in length {sorted(lengths)}")
    (length,) = lengths
    if steps < 1 or min(e.length for e in second) < length + steps:
        raise ValueError(f"{longer!r} episodes must run {steps} (>= 1) steps past {prefix!r}'s "
                         f"length {length}; the shortest has {min(e.length for e in second)}")
    rest = np.stack([e.action[-1, :arm] for e in first]).mean(0)
    after = np.stack([e.action[length:length + steps, :arm] for e in second])
    distance = np.median(np.linalg.norm(after - rest, axis=2), axis=0)
    gap = np.abs(np.stack([e.joint[-1] for e in first]).mean(0)
                 - np.stack([e.joint[length - 1] for e in second]).mean(0)).max()
    moves = np.concatenate([np.linalg.norm(np.diff(e.action[:, :arm], axis=0), axis=1)
                            for e in first])
    return TailClash(prefix, longer, length, float(gap), distance, float(np.median(moves)))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dava_core.analysis.label_clash",
                                description=__doc__.splitlines()[0])
    p.add_argument("dataset", help="an HDF5 dataset of dava-collect (its train split is read)")
    p.add_argument("--prefix", default="dragging")
    p.add_argument("--longer", default="consecutive")
    p.add_argument("--steps", type=int, default=12, help="the tail hold's length")
    args = p.parse_args(argv)
    from dava_sim.dataset import DatasetError, read_dataset

    try:
        episodes = read_dataset(args.dataset, splits=["train"]).splits["train"]
        clash = tail_clash(episodes, args.prefix, args.longer, args.steps)
    except (DatasetError, ValueError) as exc:
        print(f"label_clash: error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(clash.lines()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
