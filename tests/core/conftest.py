"""Synthetic demonstration datasets for the core tests: a coloured square moves across the
image along with the joints, so images and joints are correlated as in a real demo."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from dava_sim.dataset import Episode, write_dataset

PHASES = ["neutral", "reach", "grasp"]


def synth_episode(seed: int, t: int = 12, size: int = 16, j: int = 8,
                  motion: str = "picking") -> Episode:
    r = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, t, dtype=np.float32)
    phase0 = r.uniform(0, np.pi)
    # 7 smooth arm angles [rad] and a gripper opening [m] in [0, 0.08]
    joint = np.stack([0.5 * np.sin(2 * np.pi * s * (k + 1) / 4 + phase0 + k) for k in range(j - 1)]
                     + [0.04 + 0.04 * np.cos(np.pi * s)], axis=1).astype(np.float32)
    image = np.zeros((t, size, size, 3), dtype=np.uint8)
    image[..., 2] = 40  # dark blue background
    sq = max(2, size // 5)
    for i in range(t):
        x = int((0.5 + 0.45 * joint[i, 0]) * (size - sq))
        y = int((0.5 + 0.45 * joint[i, 1]) * (size - sq))
        image[i, y:y + sq, x:x + sq] = (230, 40, 40)
    phase = np.full(t, 1, dtype=np.int8)
    phase[: max(1, t // 6)] = 0
    phase[-max(1, t // 6):] = 0
    action = np.concatenate([joint[1:], joint[-1:]])  # command = the next pose
    return Episode(motion=motion, image=image, joint=joint, action=action, phase=phase,
                   privileged={"object": np.zeros((t, 3), np.float32),
                               "object_uv": np.zeros((t, 2), np.float32)},
                   layout={"object": [0.0, 0.0]}, seed=seed)


def attrs(size: int = 16) -> dict:
    return dict(mujoco_version="3.17.0", control_hz=10, physics_dt=0.002, image_height=size,
                image_width=size, camera={"fovy": 45.0}, config={}, seed=0, phase_names=PHASES)


def write_synth(directory: Path, lengths=(12, 8, 10), val_lengths=(9,), size: int = 16,
                j: int = 8, name: str = "demo.h5", motions=("picking",)) -> Path:
    """Episode i of each split has motion ``motions[i % len(motions)]``."""
    train = [synth_episode(i, t, size, j, motions[i % len(motions)])
             for i, t in enumerate(lengths)]
    val = [synth_episode(100 + i, t, size, j, motions[i % len(motions)])
           for i, t in enumerate(val_lengths)]
    return write_dataset(Path(directory) / name, attrs(size), {"train": train, "val": val})


@pytest.fixture
def make_dataset(tmp_path: Path) -> Callable[..., Path]:
    """``make_dataset(lengths=(12, 8, 10), val_lengths=(9,), size=16) -> path`` in tmp_path."""
    return lambda **kw: write_synth(tmp_path, **kw)


@pytest.fixture(scope="session")
def synth_writer() -> Callable[..., Path]:
    """``write_synth`` for fixtures of wider scope (give it a tmp_path_factory directory)."""
    return write_synth
