"""Policies for the rollout tests: stand still, and a deterministic image-driven scripted one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


class StandStill:
    """Commands the joints it observes (the arm stays where it is)."""

    needs_images = False

    def reset(self, batch_size: int) -> None:
        self.batch = batch_size

    def step(self, image: np.ndarray, joint: np.ndarray) -> tuple[np.ndarray, dict]:
        return joint.copy(), {}


class Reactive:
    """Row-wise numpy policy that depends on the image, the joints and its own recurrent state,
    and reports fake attention points and LSTM states: every row is independent of the batch."""

    heads = 3

    def reset(self, batch_size: int) -> None:
        self.h = np.zeros((batch_size, 4))

    def step(self, image: np.ndarray, joint: np.ndarray) -> tuple[np.ndarray, dict]:
        b = image.shape[0]
        mean = image.reshape(b, -1, 3).mean(1) / 255.0  # (B,3)
        self.h = np.tanh(0.5 * self.h + np.concatenate([mean, joint[:, :1]], 1))
        out = joint.astype(np.float64).copy()
        out[:, 0] += 0.05 * self.h[:, 0]
        out[:, 1] += 0.03
        out[:, 7] = 0.04
        coords = np.stack([np.stack([0.2 + 0.2 * i + 0.1 * self.h[:, i],
                                     0.5 + 0.1 * self.h[:, 3]], -1)
                           for i in range(self.heads)], 1)
        return out.astype(np.float32), {"coords": coords,
                                        "state/h": self.h.copy(),
                                        "state/c": (2 * self.h)[:, :2].copy()}


@pytest.fixture
def stand_still() -> StandStill:
    return StandStill()


@pytest.fixture
def reactive() -> Reactive:
    return Reactive()


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    """A tiny Active+Layered model trained for one epoch on 12 real picking demonstrations
    (32x32 images) written by ``dava-collect``; returns its ``last.ckpt``."""
    from dava_core.training.train import fit_model
    from dava_sim.collect import CollectConfig, collect

    d = tmp_path_factory.mktemp("tiny")
    data = collect(CollectConfig(out=d / "demo.h5", image_size=32, motions=("picking",),
                                 val_per_motion=0), progress=False)
    ckpt, _ = fit_model("active_layered", {"path": data},
                        {"max_epochs": 1, "accelerator": "cpu", "val_every_n_epochs": 1},
                        d / "run", seed=0, progress_bar=False)
    return ckpt


@pytest.fixture
def checkpoint_store(tiny_checkpoint):
    """A factory of real sqlite MLflow stores for runs of the tiny checkpoint:
    ``make(root, experiment) -> (uri, dataset, client, experiment_id)``, with the fixture's
    dataset copied to ``root/d.h5`` (the selection set's seed, the blind's plans) and the
    store at ``root/mlflow.db``."""
    import shutil

    from dava_core.experiments import tracking as tr

    def make(root: Path, experiment: str):
        data = root / "d.h5"
        shutil.copy(Path(tiny_checkpoint).parents[2] / "demo.h5", data)
        uri = f"sqlite:///{root / 'mlflow.db'}"
        client = tr.connect(uri)
        exp = client.create_experiment(experiment, artifact_location=(root / "art").as_uri())
        return uri, data, client, exp

    return make
