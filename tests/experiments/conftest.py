"""Fixtures for the tests of dava_core.experiments: a real sqlite MLflow store per test."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest


@pytest.fixture
def tracking_uri(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, migrated_mlflow_db: Path) -> str:
    """A fresh, already migrated sqlite store under tmp_path; the environment cannot
    redirect it (MLFLOW_TRACKING_URI unset, DAVA_HOME = tmp_path)."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    db = tmp_path / "mlruns" / "mlflow.db"
    db.parent.mkdir(parents=True)
    shutil.copyfile(migrated_mlflow_db, db)
    return f"sqlite:///{db}"


@pytest.fixture
def fresh_tracking_uri(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """Like ``tracking_uri`` but the file does not exist yet."""
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    return f"sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}"
