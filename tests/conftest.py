"""Shared test set-up: headless rendering before anything imports MuJoCo, one torch thread,
a migrated MLflow sqlite template."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    """The test networks are tiny: one intra-op thread is as fast and does not fight the other
    processes on the 2 cores (OpenMP spin-waits collapse under oversubscription; measured 16x
    slower per iteration with 2 threads under load). Session scope: it also covers module- and
    session-scoped training fixtures. Subprocesses (dava-train jobs) set their own threads."""
    try:
        import torch
    except ImportError:  # pragma: no cover - dava_sim alone needs no torch
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def migrated_mlflow_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One sqlite file with MLflow's tables created (migrations take ~2 s per fresh file);
    tests copy it instead of migrating their own."""
    from dava_core.experiments.tracking import connect

    db = tmp_path_factory.mktemp("mlflow_template") / "mlflow.db"
    connect(f"sqlite:///{db}")
    return db
