"""Fixtures for the dava-tune tests: one tiny dataset (one picking demonstration + one
validation episode, 32x32, collected once), and a fresh home per test (``DAVA_HOME``: data,
sqlite MLflow store, Optuna storage and reports all under tmp_path), so the repository's own
stores are never touched."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from dava_sim.collect import CollectConfig, collect

    out = tmp_path_factory.mktemp("tune_data") / "smoke.h5"
    return collect(CollectConfig(out=out, limit=1, image_size=32, motions=("picking",),
                                 val_per_motion=1), progress=False)


@pytest.fixture
def home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tiny_dataset: Path,
         migrated_mlflow_db: Path) -> Path:
    """``DAVA_HOME`` with ``data/smoke.h5`` (the smoke preset's dataset) and a migrated,
    empty MLflow store; MLFLOW_TRACKING_URI cannot redirect it."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    monkeypatch.setenv("MUJOCO_GL", "egl")
    (tmp_path / "data").mkdir()
    os.symlink(tiny_dataset, tmp_path / "data" / "smoke.h5")
    (tmp_path / "mlruns").mkdir()
    shutil.copyfile(migrated_mlflow_db, tmp_path / "mlruns" / "mlflow.db")
    return tmp_path
