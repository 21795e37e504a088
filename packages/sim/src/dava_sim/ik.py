"""Damped-least-squares inverse kinematics for the gripper site (top-down grasps).

Kinematics only: it runs ``mj_kinematics`` + ``mj_comPos`` on a private ``MjData`` copy and
never steps the physics of the environment it is given.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .scene import ARM_JOINTS, JOINT_RANGES

# top-down gripper: hand z -> world -z, hand y -> world y (a pitch of pi), so the fingers
# close along world y
_R_DOWN = np.diag([-1.0, 1.0, -1.0])


def top_down_rotation(yaw: float) -> np.ndarray:
    """World rotation (3,3) of the hand pointing down, rotated by ``yaw`` [rad] about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rz @ _R_DOWN


class IKSolver:
    """DLS IK on the 7 arm joints for a site pose; redundancy resolved towards ``rest``.

    ``solve(pos (3,), rot (3,3), q_init (7,)) -> q (7,)`` [rad], within the joint limits.
    """

    def __init__(self, model: mujoco.MjModel, site: str = "gripper_tip",
                 rest: np.ndarray | None = None, damping: float = 1e-3) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.site_id = model.site(site).id
        self.qadr = np.array([model.joint(j).qposadr[0] for j in ARM_JOINTS])
        self.dadr = np.array([model.joint(j).dofadr[0] for j in ARM_JOINTS])
        self.lo = np.array([r[0] for r in JOINT_RANGES]) + 1e-3
        self.hi = np.array([r[1] for r in JOINT_RANGES]) - 1e-3
        self.rest = rest
        self.damping = damping
        self._jp = np.zeros((3, model.nv))
        self._jr = np.zeros((3, model.nv))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Site position (3,) and rotation (3,3) at arm angles ``q`` (7,)."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return (self.data.site_xpos[self.site_id].copy(),
                self.data.site_xmat[self.site_id].reshape(3, 3).copy())

    def solve(self, pos: np.ndarray, rot: np.ndarray, q_init: np.ndarray,
              iters: int = 100, tol: float = 1e-4) -> tuple[np.ndarray, float]:
        """Arm angles (7,) reaching ``pos``/``rot``, and the final position error [m]."""
        q = np.clip(np.asarray(q_init, dtype=float).copy(), self.lo, self.hi)
        tq = np.empty(4)
        mujoco.mju_mat2Quat(tq, np.asarray(rot, dtype=float).ravel())
        cq = np.empty(4)
        err = np.empty(6)
        for _ in range(iters):
            x, r = self.forward(q)
            mujoco.mj_comPos(self.model, self.data)
            err[:3] = pos - x
            mujoco.mju_mat2Quat(cq, r.ravel())
            mujoco.mju_subQuat(err[3:], tq, cq)
            # orientation error in the site frame -> world frame
            err[3:] = r @ err[3:]
            if np.linalg.norm(err[:3]) < tol and np.linalg.norm(err[3:]) < 10 * tol:
                break
            mujoco.mj_jacSite(self.model, self.data, self._jp, self._jr, self.site_id)
            jac = np.vstack([self._jp[:, self.dadr], self._jr[:, self.dadr]])
            jjt = jac @ jac.T + self.damping * np.eye(6)
            dq = jac.T @ np.linalg.solve(jjt, err)
            if self.rest is not None:
                # null-space pull towards the rest posture keeps solutions consistent; the
                # exact (undamped) projector so that it does not leak into the task
                null = np.eye(7) - np.linalg.pinv(jac) @ jac
                dq += null @ (0.1 * (self.rest - q))
            step = np.linalg.norm(dq)
            if step > 0.3:
                dq *= 0.3 / step
            q = np.clip(q + dq, self.lo, self.hi)
        x, _ = self.forward(q)
        return q, float(np.linalg.norm(pos - x))
