"""Tiny synthetic demonstrations for the baseline tests: a bright disc whose position follows
two of the joints over a dark background, so image and motion are correlated."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from dava_sim.dataset import Episode, write_dataset

J = 8
SIZE = 16
PHASES = ["neutral", "move"]


def disc_episode(seed: int, length: int, size: int = SIZE) -> Episode:
    """``length`` steps: 7 sinusoidal arm joints [rad] + a gripper [m]; the disc tracks joints
    0 and 1."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, length)[:, None]
    freq = rng.uniform(0.5, 1.5, (1, J - 1))
    offset = rng.uniform(-1.0, 1.0, (1, J - 1))
    arm = 0.6 * np.sin(2 * np.pi * freq * s + offset)
    grip = 0.04 - 0.03 * s
    joint = np.concatenate([arm, grip], 1).astype(np.float32)
    yy, xx = np.mgrid[0:size, 0:size]
    cx = (0.5 + 0.6 * joint[:, 0]) * (size - 1)
    cy = (0.5 + 0.6 * joint[:, 1]) * (size - 1)
    d2 = (xx[None] - cx[:, None, None]) ** 2 + (yy[None] - cy[:, None, None]) ** 2
    disc = np.exp(-d2 / (2 * (size / 8) ** 2))
    image = np.empty((length, size, size, 3), np.uint8)
    image[..., 0] = (30 + 220 * disc).astype(np.uint8)
    image[..., 1] = (20 + 60 * disc).astype(np.uint8)
    image[..., 2] = 60
    phase = np.ones(length, np.int8)
    phase[:2] = 0
    action = np.concatenate([joint[1:], joint[-1:]])  # command = the next pose
    return Episode(motion="picking", image=image, joint=joint, action=action, phase=phase,
                   privileged={"object": np.zeros((length, 3), np.float32),
                               "object_uv": np.stack([cx, cy], 1).astype(np.float32) / size},
                   layout={"object": [0.0, 0.0]}, seed=seed)


def write_discs(directory: Path, lengths=(10, 8), val_lengths=(9,), size: int = SIZE) -> Path:
    attrs = dict(mujoco_version="3.17.0", control_hz=10, physics_dt=0.002, image_height=size,
                 image_width=size, camera={"fovy": 45.0}, config={}, seed=0,
                 phase_names=PHASES)
    splits = {"train": [disc_episode(i, t, size) for i, t in enumerate(lengths)],
              "val": [disc_episode(50 + i, t, size) for i, t in enumerate(val_lengths)]}
    return write_dataset(Path(directory) / "discs.h5", attrs, splits)


@pytest.fixture(scope="session")
def disc_writer() -> Callable[..., Path]:
    """``disc_writer(directory, lengths=(10, 8), val_lengths=(9,), size=16) -> path``."""
    return write_discs
