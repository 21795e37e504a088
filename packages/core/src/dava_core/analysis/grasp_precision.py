"""Is the fit precise enough to grasp? The commanded gripper position, in centimetres.

A joint loss says little about success: the bottle is 6.6 cm wide and the open gripper 8 cm,
so the expert's own pick fails once the bottle sits more than 2 cm off the planned grasp in
either direction (measured by moving the bottle after the expert planned its grasp, 0.5 cm at
a time, ``tests/sim/test_grasp_tolerance.py``; 1 cm along the pads with the first, 2.4 cm
pads). This probe turns the teacher-forced command error into the distance that decides a
grasp: it runs each episode teacher-forced, puts the predicted and the demonstrated arm command
through the arm's forward kinematics, and compares where each would put the gripper tip::

    precision/tip_cm        mean distance between the two tips over every step [cm]
    precision/grasp_tip_cm  the same at the steps where the demonstration closes the gripper
                            (each grasp of the bottle or the tool handle) [cm]

A model whose ``grasp_tip_cm`` is several times the 1-2 cm tolerance cannot pick in closed loop,
whatever else it does right (measured: Active+Layered at 150 epochs, 2.6-3.7 cm on the training
layouts themselves). It needs no rendering: the dataset's frames are the images.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import mujoco
import numpy as np
import torch
from dava_sim.dataset import Episode
from dava_sim.ik import IKSolver
from dava_sim.scene import ARM_JOINTS as ARM_JOINT_NAMES
from dava_sim.scene import GRIPPER_MAX_OPENING, build_scene_xml

from dava_core.analysis.teacher_forcing import teacher_forced
from dava_core.data.normalize import Normalizer

PRECISION_PREFIX = "precision"
TIP_METRIC = f"{PRECISION_PREFIX}/tip_cm"
GRASP_TIP_METRIC = f"{PRECISION_PREFIX}/grasp_tip_cm"
ARM_JOINTS = len(ARM_JOINT_NAMES)  # the joint vector: these angles, then the gripper
# the expert's own pick fails beyond this offset from the planned grasp (either axis)
GRASP_TOLERANCE_CM = 2.0


@cache
def _solver() -> IKSolver:
    return IKSolver(mujoco.MjModel.from_xml_string(build_scene_xml()))


def tip_positions(commands: np.ndarray) -> np.ndarray:
    """Gripper-tip positions ``(T, 3)`` [m] of raw arm commands ``(T, >= 7)`` [rad]."""
    ik = _solver()
    return np.stack([ik.forward(np.asarray(q[:ARM_JOINTS], dtype=float))[0] for q in commands])


def grasp_steps(action: np.ndarray) -> np.ndarray:
    """Steps at which the demonstrated gripper command closes: it falls below half the full
    opening, having been above it the step before. ``action`` raw ``(T, J)``, gripper last."""
    open_ = action[:, -1] > 0.5 * GRIPPER_MAX_OPENING
    return np.flatnonzero(open_[:-1] & ~open_[1:]) + 1


def tip_errors(module: torch.nn.Module, episode: Episode) -> np.ndarray:
    """Per step, the distance ``(T,)`` [m] between the tips of the predicted and the
    demonstrated command, teacher-forced on ``episode``'s frames and observed joints."""
    norm: Normalizer = module.normalizer  # type: ignore[assignment]
    out = teacher_forced(module, episode.image, episode.joint)["joint"]
    pred = norm.denormalize_joint_np(out.float().cpu().numpy())
    return np.linalg.norm(tip_positions(pred) - tip_positions(episode.action), axis=-1)


def precision_metrics(module: torch.nn.Module, episodes: Sequence[Episode]) -> dict[str, float]:
    """``precision/tip_cm`` and (when some episode grasps) ``precision/grasp_tip_cm``."""
    if not episodes:
        raise ValueError("the precision probe needs at least one episode")
    every, at_grasp = [], []
    for ep in episodes:
        err = tip_errors(module, ep)
        every.append(err)
        at_grasp.append(err[grasp_steps(ep.action)])
    out = {TIP_METRIC: 100.0 * float(np.concatenate(every).mean())}
    grasps = np.concatenate(at_grasp)
    if grasps.size:
        out[GRASP_TIP_METRIC] = 100.0 * float(grasps.mean())
    return out
