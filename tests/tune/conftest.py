"""Fixtures for the dava-tune tests: one tiny dataset (one picking demonstration + one
validation episode, 32x32, collected once), and a fresh home per test (``DAVA_HOME``: data,
sqlite MLflow store, Optuna storage and reports all under tmp_path), so the repository's own
stores are never touched."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import torch


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dava_sim.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("tune_data") / "smoke.h5"
    return collect(CollectConfig(out=out, limit=1, image_size=32, motions=("picking",),
                                 val_per_motion=1), progress=False)


@pytest.fixture(scope="session")
def _migrated_mlflow(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An MLflow sqlite file with its tables created once (~2 s per fresh file)."""
    from dava_core.tracking import connect

    db = tmp_path_factory.mktemp("tune_mlflow") / "mlflow.db"
    connect(f"sqlite:///{db}")
    return db


@pytest.fixture
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tiny_dataset: Path,
         _migrated_mlflow: Path) -> Path:
    """``DAVA_HOME`` with ``data/smoke.h5`` (the smoke preset's dataset) and a migrated,
    empty MLflow store; MLFLOW_TRACKING_URI cannot redirect it."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    monkeypatch.setenv("MUJOCO_GL", "egl")
    (tmp_path / "data").mkdir()
    os.symlink(tiny_dataset, tmp_path / "data" / "smoke.h5")
    (tmp_path / "mlruns").mkdir()
    shutil.copyfile(_migrated_mlflow, tmp_path / "mlruns" / "mlflow.db")
    return tmp_path


@pytest.fixture(autouse=True)
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
