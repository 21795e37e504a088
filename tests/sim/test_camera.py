"""The camera projection agrees with what the renderer draws."""

import json

import mujoco
import numpy as np
import pytest
from dava_sim.camera import camera_info, project
from dava_sim.env import ToolUseEnv
from dava_sim.layouts import training_layouts
from dava_sim.scene import build_scene_xml

MARKERS = ((0.45, 0.2, 0.05), (0.68, 0.05, 0.1), (0.55, -0.18, 0.02), (0.38, -0.05, 0.2),
           (0.75, 0.3, 0.0))


@pytest.mark.parametrize("size", [(64, 64), (48, 80)])
def test_marker_centroids_match_projection(size: tuple[int, int]) -> None:
    h, w = size
    model = mujoco.MjModel.from_xml_string(
        build_scene_xml((), markers=MARKERS, marker_radius=0.03))
    data = mujoco.MjData(model)
    data.qpos[model.joint("object").qposadr[0]] = 2.0  # out of the way
    mujoco.mj_forward(model, data)
    cam = model.camera("head").id
    renderer = mujoco.Renderer(model, height=h, width=w)
    renderer.enable_segmentation_rendering()
    renderer.update_scene(data, camera=cam)
    seg = renderer.render()
    renderer.close()
    uv = project(model, data, cam, np.array(MARKERS), w, h)
    for i in range(len(MARKERS)):
        gid = model.geom(f"marker{i}").id
        mask = (seg[:, :, 0] == gid) & (seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
        assert mask.sum() >= 4, f"marker {i} not visible"
        rows, cols = np.nonzero(mask)
        centroid = np.array([cols.mean() + 0.5, rows.mean() + 0.5])  # pixel centres
        expected = uv[i] * [w, h]
        assert np.linalg.norm(centroid - expected) < 1.5, (i, centroid, expected)


def test_env_projection_and_camera_info() -> None:
    env = ToolUseEnv(training_layouts("picking")[0], image_size=(64, 64))
    try:
        priv = env.privileged()
        uv = env.project(np.stack([priv[k] for k in priv]))
        assert uv.shape == (4, 2)
        assert np.all((uv >= 0) & (uv <= 1))
        info = env.camera_info()
        json.dumps(info)
        assert info["width"] == 64 and info["height"] == 64 and len(info["xmat"]) == 9
        # the object's projected centre lands on bottle-coloured pixels
        img = env.render().astype(int)
        c, r = (uv[3] * 64).astype(int)
        patch = img[r - 1:r + 2, c - 1:c + 2].reshape(-1, 3)
        assert np.any(patch[:, 2] > patch[:, 0] + 20)  # bluish bottle, not the brown table
    finally:
        env.close()


def test_project_behind_camera_is_nan() -> None:
    model = mujoco.MjModel.from_xml_string(build_scene_xml(()))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    cam = model.camera("head").id
    info = camera_info(model, data, cam, 64, 64)
    behind = np.array(info["pos"]) + 0.5 * np.array(info["xmat"]).reshape(3, 3)[:, 2]
    assert np.all(np.isnan(project(model, data, cam, behind[None], 64, 64)))
