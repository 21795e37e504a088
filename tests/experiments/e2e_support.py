"""What the end-to-end tests share: the real ``dava-train`` in a process of its own, with its
own ``DAVA_HOME`` (the repository's store is never touched), and the smoke dataset."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr

BIN = Path(sys.executable).parent
SMOKE_TRIALS = 2
EXPERIMENT = "table1-smoke"
SWEEP = ["--multirun", "--config-dir", str(dc.sweeps_dir()), "--config-name", "table1",
         "experiment=smoke", "seed=0"]
EXPECTED_ARTIFACTS = {"config/resolved_config.yaml", "checkpoints/last.ckpt", "eval/trials.csv",
                      "eval/metrics.json"}


def smoke_env(home: Path) -> dict[str, str]:
    """The environment of a process that uses ``home`` as its repository root."""
    env = {**os.environ, "DAVA_HOME": str(home), "MUJOCO_GL": "egl", "HYDRA_FULL_ERROR": "0"}
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def run_train(args: list[str], home: Path, timeout: float = 400
              ) -> subprocess.CompletedProcess[str]:
    """``dava-train ARGS`` with ``home`` as its repository root."""
    return subprocess.run([str(BIN / "dava-train"), *args], env=smoke_env(home), cwd=home,
                          capture_output=True, text=True, timeout=timeout)


def collect_smoke(home: Path) -> Path:
    """The smoke preset's tiny dataset (one train + one val episode per motion, 32x32)."""
    from dava_sim.collect import CollectConfig, collect

    return collect(CollectConfig(out=home / "data" / "smoke.h5", limit=1, val_per_motion=1,
                                 image_size=32), progress=False)


def list_artifacts(client: tr.MlflowClient, run_id: str) -> set[str]:
    found: set[str] = set()
    stack: list[str | None] = [None]
    while stack:
        for info in client.list_artifacts(run_id, stack.pop()):
            (stack.append(info.path) if info.is_dir else found.add(info.path))
    return found


def cell_actions(sweep_dir: Path) -> dict[str, str]:
    """``{<model>-s<seed>: skip|resume|new}`` of one multirun (job folders ``<num>_<cell>``)."""
    return {f.parent.name.split("_", 1)[1]: f.read_text().split()[0]
            for f in sweep_dir.glob("*/cell.txt")}


def newest_sweep(home: Path) -> Path:
    return sorted((home / "multirun" / "table1" / "smoke").iterdir())[-1]
