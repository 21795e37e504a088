"""The Table I sweep as a real Hydra multirun (joblib, 2 jobs) of a stand-in train app: a failed
job is FAILED and the others finish; the same command again trains only what is missing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from dava_core import config as dc
from dava_core import tracking as tr
from hydra import compose, initialize_config_module

STUB = Path(__file__).with_name("stub_train.py")


def _run(args: list[str], home: Path, **env: str) -> subprocess.CompletedProcess[str]:
    full_env = {**os.environ, "DAVA_HOME": str(home), **env}
    full_env.pop("MLFLOW_TRACKING_URI", None)
    return subprocess.run([sys.executable, str(STUB), *args], env=full_env, capture_output=True,
                          text=True, timeout=120)


def _cells(home: Path) -> dict[str, str]:
    files = sorted((home / "multirun" / "table1" / "smoke").glob("*/*/cell.txt"))
    return {f.parent.name: f.read_text().split()[0] for f in files[-4:]}


@pytest.mark.slow
def test_sweep_fails_one_job_then_resumes(tracking_uri: str, tmp_path: Path) -> None:
    sweep = ["--multirun", "--config-dir", str(dc.sweeps_dir()), "--config-name", "table1",
             "experiment=smoke", "model=active_layered,vanilla_fcn", "seed=0,1",
             f"tracking.uri={tracking_uri}", "trainer.max_epochs=3"]
    first = _run(sweep, tmp_path, STUB_FAIL="vanilla_fcn-s1")
    assert first.returncode != 0 and "injected failure" in first.stderr
    client = tr.connect(tracking_uri)
    exp = client.get_experiment_by_name("table1-smoke").experiment_id
    runs = {r.info.run_name: r for r in client.search_runs([exp])}
    assert sorted(runs) == ["active_layered-s0", "active_layered-s1", "vanilla_fcn-s0",
                            "vanilla_fcn-s1"]
    assert runs["vanilla_fcn-s1"].info.status == "FAILED"
    assert "injected failure" in runs["vanilla_fcn-s1"].data.tags[tr.TAG_ERROR]
    for name in ("active_layered-s0", "active_layered-s1", "vanilla_fcn-s0"):
        run = runs[name]
        assert run.info.status == "FINISHED" and tr.TAG_ERROR not in run.data.tags
        assert run.data.metrics["success/dragging/trials"] == 2
        assert run.data.tags[tr.TAG_SWEEP] == "table1" and run.data.tags[tr.TAG_PRESET] == "smoke"
        assert run.data.params["torch_threads"] == str(dc.threads_per_job(2))
        history = client.get_metric_history(run.info.run_id, tr.VAL_LOSS_JOINT)
        assert [m.step for m in history] == [0, 1, 2]

    second = _run(sweep, tmp_path)
    assert second.returncode == 0, second.stderr[-2000:]
    assert _cells(tmp_path) == {"active_layered-s0": "skip", "active_layered-s1": "skip",
                                "vanilla_fcn-s0": "skip", "vanilla_fcn-s1": "new"}
    statuses = sorted(r.info.status for r in client.search_runs([exp]))
    assert statuses == ["FAILED"] + ["FINISHED"] * 4


def test_bad_config_exits_non_zero_with_its_message(
    tracking_uri: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        cfg = compose("config", ["trainer.max_epochs=-1", f"tracking.uri={tracking_uri}"])
    with pytest.raises(SystemExit) as exit_:
        dc.check_or_exit(cfg, check_dataset=False)
    assert exit_.value.code == 2
    assert "dava-train: error: trainer.max_epochs must be a positive number" in (
        capsys.readouterr().err)


def test_callback_prepares_the_store_once_before_the_jobs(tracking_uri: str) -> None:
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        cfg = compose("config", [f"tracking.uri={tracking_uri}"])
    tr.InitTrackingCallback().on_multirun_start(cfg)
    assert tr.connect(tracking_uri).get_experiment_by_name("dava-quick") is not None
