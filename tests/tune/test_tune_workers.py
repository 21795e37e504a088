"""Two ``dava-tune`` processes on one sqlite study (fresh storage: they race to create the
tables, the study and the MLflow parent run) finish the budget with no duplicated or lost
trials."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from dava_core.experiments import tracking as tr
from dava_core.experiments import tune

# Minutes of training or many processes: the full tier (make test-full), not make test.
pytestmark = pytest.mark.slow

TOTAL = 4


def test_two_workers_share_one_sqlite_study(home: Path) -> None:
    env = {**os.environ, "DAVA_HOME": str(home), "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "dava_core.experiments.tune", "smoke", "--n-trials", str(TOTAL)]
    t0 = time.perf_counter()
    procs = [subprocess.Popen(cmd, env=env, cwd=home, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=240) for p in procs]
    print(f"\ntwo workers, {TOTAL} trials: {time.perf_counter() - t0:.0f} s")
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]

    study = optuna.load_study(study_name="smoke", storage=tune.default_storage("smoke", home))
    trials = study.get_trials()
    assert sorted(t.number for t in trials) == list(range(TOTAL))  # none lost or extra
    assert all(t.state.name == "COMPLETE" for t in trials)
    assert study.user_attrs[tune.ATTR_WORKERS] == 2
    print("trials per worker:", sorted(t.user_attrs[tune.ATTR_WORKER] for t in trials))

    client = tr.connect(None)
    exp = client.get_experiment_by_name(tune.DEFAULT_EXPERIMENT)
    runs = client.search_runs([exp.experiment_id], max_results=100)
    parents = [r for r in runs if tune.TAG_PARENT not in r.data.tags]
    children = [r for r in runs if tune.TAG_PARENT in r.data.tags]
    assert len(parents) == 1 and parents[0].info.status == "FINISHED"
    assert sorted(int(r.data.tags[tune.TAG_TRIAL]) for r in children) == list(range(TOTAL))
    assert {r.data.tags[tune.TAG_PARENT] for r in children} == {parents[0].info.run_id}
    assert {t.user_attrs[tune.ATTR_RUN] for t in trials} == {r.info.run_id for r in children}
    assert all(r.info.status == "FINISHED" for r in children)
