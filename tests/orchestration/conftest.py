"""Fixtures for the orchestration tests: a real sqlite MLflow store per test, no mocks."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def _migrated_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One sqlite file with MLflow's tables created (migrations take ~2 s per fresh file)."""
    from dava_core.tracking import connect

    db = tmp_path_factory.mktemp("template") / "mlflow.db"
    connect(f"sqlite:///{db}")
    return db


@pytest.fixture
def tracking_uri(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, _migrated_db: Path) -> str:
    """A fresh, already migrated sqlite store under tmp_path; the environment cannot
    redirect it (MLFLOW_TRACKING_URI unset, DAVA_HOME = tmp_path)."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    db = tmp_path / "mlruns" / "mlflow.db"
    db.parent.mkdir(parents=True)
    shutil.copyfile(_migrated_db, db)
    return f"sqlite:///{db}"


@pytest.fixture
def fresh_tracking_uri(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """Like ``tracking_uri`` but the file does not exist yet."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    return f"sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}"
