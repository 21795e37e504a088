"""Pinhole model of a MuJoCo camera: projection to normalised image coordinates.

MuJoCo cameras look along their local -z with +x to the right and +y up; ``fovy`` is the
vertical field of view and pixels are square. Normalised coordinates: ``x = column / W``,
``y = row / H`` with the origin at the top-left image corner, so pixel ``(r, c)`` covers
``[c/W, (c+1)/W) x [r/H, (r+1)/H)``.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np


def project(model: mujoco.MjModel, data: mujoco.MjData, camera: int, points: np.ndarray,
            width: int, height: int) -> np.ndarray:
    """Project world points (N,3) [m] to normalised image coordinates (N,2) (x=col, y=row).

    Points behind the camera get NaN. Uses the current ``data.cam_xpos``/``cam_xmat``.
    """
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    pos = data.cam_xpos[camera]
    rot = data.cam_xmat[camera].reshape(3, 3)
    local = (pts - pos) @ rot  # rows: R^T (p - pos)
    depth = -local[:, 2]
    focal = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[camera]) / 2)  # pixels
    with np.errstate(divide="ignore", invalid="ignore"):
        col = 0.5 * width + focal * local[:, 0] / depth
        row = 0.5 * height - focal * local[:, 1] / depth
    out = np.stack([col / width, row / height], axis=1)
    out[depth <= 0] = np.nan
    return out


def camera_info(model: mujoco.MjModel, data: mujoco.MjData, camera: int, width: int,
                height: int) -> dict[str, Any]:
    """Intrinsics and extrinsics as plain JSON-serialisable values.

    ``fovy`` [deg], ``width``/``height`` [px], ``focal_px``, ``pos`` (3,) [m] and ``xmat``
    (9,) row-major world-from-camera rotation, plus ``name`` and the convention.
    """
    focal = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[camera]) / 2)
    return {
        "name": model.camera(camera).name,
        "fovy": float(model.cam_fovy[camera]),
        "width": int(width),
        "height": int(height),
        "focal_px": float(focal),
        "pos": [float(v) for v in data.cam_xpos[camera]],
        "xmat": [float(v) for v in data.cam_xmat[camera]],
        "convention": "camera looks along -z, x right, y up; image x = col/W, y = row/H",
    }
