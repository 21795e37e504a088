"""MLflow helpers against a real sqlite store: cells, params, failures, parallel writers,
unreachable servers."""

from __future__ import annotations

import multiprocessing as mp
import socket
import time
from pathlib import Path

import pytest
from dava_core.experiments import cells
from dava_core.experiments import tracking as tr

CFG = {"model": {"name": "active_layered", "heads": 4}, "seed": 0, "trainer": {"lr": 1e-3},
       "paths": {"root": "/somewhere"}, "tracking": {"uri": None}}


def test_default_uri_is_sqlite_under_the_repo(monkeypatch: pytest.MonkeyPatch,
                                               tmp_path: Path) -> None:
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    monkeypatch.setenv("DAVA_HOME", str(tmp_path))
    assert tr.resolve_tracking_uri() == f"sqlite:///{tmp_path}/mlruns/mlflow.db"
    assert tr.artifact_root(tr.resolve_tracking_uri()) == (tmp_path / "mlruns/artifacts").as_uri()
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "http://example:5000")
    assert tr.resolve_tracking_uri() == "http://example:5000"
    assert tr.resolve_tracking_uri("sqlite:////x.db") == "sqlite:////x.db"
    monkeypatch.delenv("DAVA_HOME")
    assert (tr.repo_root() / "packages" / "core").is_dir()


def test_reports_name_files_without_the_machine(monkeypatch: pytest.MonkeyPatch,
                                               tmp_path: Path) -> None:
    """A committed report names a file under the workspace by its relative path, one elsewhere
    by its name: no absolute path of the machine that wrote it."""
    home = tmp_path / "home"
    (home / "data").mkdir(parents=True)
    monkeypatch.setenv("DAVA_HOME", str(home))
    assert tr.workspace_label(home / "data" / "quick.h5") == "data/quick.h5"
    assert tr.workspace_label(tmp_path / "elsewhere" / "x.h5") == "x.h5"
    uri = tr.default_tracking_uri(home)
    assert tr.store_label(uri) == "`sqlite:///mlruns/mlflow.db` (under the repo)"
    assert tr.store_label(f"sqlite:///{tmp_path}/other.db") == "`sqlite:///other.db`"
    assert tr.store_label("http://example:5000") == "`http://example:5000`"


def test_cell_new_then_skip_then_resume(tracking_uri: str) -> None:
    client = tr.connect(tracking_uri)
    cell = cells.open_cell(client, "exp", model="active_layered", seed=0, cfg=CFG, preset="smoke",
                        sweep="table1", dataset_checksum="abc")
    assert cell.action == "new"
    run = client.get_run(cell.run_id)
    assert run.info.run_name == "active_layered-s0"
    assert run.data.tags[tr.TAG_PRESET] == "smoke"
    assert run.data.tags[tr.TAG_DATASET_CHECKSUM] == "abc"
    assert len(run.data.tags[tr.TAG_GIT_COMMIT]) in (40, len("unknown"))
    assert run.data.params["model.heads"] == "4"
    # A job killed mid-training (still RUNNING) is resumed into the same run.
    again = cells.open_cell(client, "exp", model="active_layered", seed=0, cfg=CFG)
    assert (again.action, again.run_id) == ("resume", cell.run_id)
    cells.finish_run(client, cell.run_id)
    # Paths and tracking settings do not change the cell; the learning rate does.
    moved = {**CFG, "paths": {"root": "/elsewhere"}}
    assert cells.find_finished_run(client, cell.experiment_id, "active_layered", 0,
                                tr.config_hash(moved)).info.run_id == cell.run_id
    skip = cells.open_cell(client, "exp", model="active_layered", seed=0, cfg=moved)
    assert (skip.action, skip.run_id) == ("skip", cell.run_id)
    other = cells.open_cell(client, "exp", model="active_layered", seed=0,
                         cfg={**CFG, "trainer": {"lr": 1e-4}})
    assert other.action == "new" and other.run_id != cell.run_id
    assert cells.open_cell(client, "exp", model="active_layered", seed=1, cfg=CFG).action == "new"


def test_many_and_long_params_are_batched(tracking_uri: str) -> None:
    client = tr.connect(tracking_uri)
    exp = tr.get_or_create_experiment(client, "exp")
    run = client.create_run(exp)
    cfg = {"g": {f"p{i}": i for i in range(650)}, "long": "x" * 10_000, "lst": [1, 2]}
    assert tr.log_params(client, run.info.run_id, cfg) == 652
    params = client.get_run(run.info.run_id).data.params
    assert len(params) == 652 and params["g.p649"] == "649" and params["lst"] == "[1, 2]"
    assert params["long"].endswith("[truncated]") and len(params["long"]) <= 6000


def test_failed_job_is_marked_and_the_next_is_unaffected(tracking_uri: str) -> None:
    client = tr.connect(tracking_uri)
    bad = cells.open_cell(client, "exp", model="vanilla_fcn", seed=0, cfg=CFG)
    with pytest.raises(ValueError), cells.run_guard(client, bad.run_id):
        raise ValueError("loss is nan at epoch 3")
    run = client.get_run(bad.run_id)
    assert run.info.status == "FAILED"
    assert run.data.tags[tr.TAG_ERROR].startswith("ValueError: loss is nan at epoch 3")
    # FAILED is not resumed: the rerun gets a fresh run; nothing leaks into it.
    good = cells.open_cell(client, "exp", model="vanilla_fcn", seed=0, cfg=CFG)
    assert good.action == "new" and good.run_id != bad.run_id
    with cells.run_guard(client, good.run_id):
        tr.log_metrics(client, good.run_id, {"val/loss_joint": 0.5}, step=1)
    assert client.get_run(good.run_id).info.status == "FINISHED"
    assert tr.TAG_ERROR not in client.get_run(good.run_id).data.tags


def test_killed_run_resumes_by_id(tracking_uri: str) -> None:
    client = tr.connect(tracking_uri)
    cell = cells.open_cell(client, "exp", model="passive_single", seed=2, cfg=CFG)
    with pytest.raises(KeyboardInterrupt), cells.run_guard(client, cell.run_id):
        raise KeyboardInterrupt
    assert client.get_run(cell.run_id).info.status == "KILLED"
    assert cells.resume_run(client, cell.run_id).info.status == "RUNNING"
    cells.finish_run(client, cell.run_id)
    with pytest.raises(tr.TrackingError, match="FINISHED"):
        cells.resume_run(client, cell.run_id)


def test_success_metric_names() -> None:
    assert tr.success_metric("dragging", "rate") == "success/dragging/rate"
    assert tr.success_metrics({"picking": (27, 30)}) == {
        "success/picking/count": 27.0, "success/picking/trials": 30.0,
        "success/picking/rate": 0.9}
    with pytest.raises(ValueError, match="motions"):
        tr.success_metric("pushing", "rate")  # type: ignore[arg-type]


EPOCHS = 10


def _job(uri: str, seed: int) -> None:
    client = tr.connect(uri)
    cell = cells.open_cell(client, "parallel", model="active_layered", seed=seed, cfg=CFG)
    with cells.run_guard(client, cell.run_id):
        for epoch in range(EPOCHS):
            tr.log_metrics(client, cell.run_id, {"train/loss": 1.0 / (epoch + 1),
                                                 "val/loss_joint": 2.0 / (epoch + 1)}, step=epoch)
        tr.log_metrics(client, cell.run_id, tr.success_metrics({"picking": (seed, 30)}))


@pytest.mark.slow
def test_four_parallel_processes_lose_nothing(fresh_tracking_uri: str) -> None:
    tracking_uri = fresh_tracking_uri
    # Processes start together on a fresh database: they also race to create its tables.
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_job, args=(tracking_uri, s)) for s in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(90)
    assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    client = tr.connect(tracking_uri)
    exp = client.get_experiment_by_name("parallel")
    runs = client.search_runs([exp.experiment_id])
    assert sorted(r.info.run_name for r in runs) == [f"active_layered-s{s}" for s in range(4)]
    for r in runs:
        assert r.info.status == "FINISHED"
        for key in ("train/loss", "val/loss_joint"):
            assert [m.step for m in client.get_metric_history(r.info.run_id, key)] == list(
                range(EPOCHS))
        assert r.data.metrics["success/picking/count"] == int(r.data.tags[tr.TAG_SEED])


class _LosesTheDatasetRace:
    """A client whose first ``log_inputs`` fails as a tracking server's does when another job
    inserted the same dataset between the store's check and its insert (the call is rolled
    back); every other call goes to the real client."""

    RACE = ("BAD_REQUEST: (sqlite3.IntegrityError) UNIQUE constraint failed: "
            "datasets.experiment_id, datasets.name, datasets.digest")

    def __init__(self, client: tr.MlflowClient, error: str = RACE) -> None:
        self.client, self.error, self.calls = client, error, 0

    def log_inputs(self, *args, **kwargs):
        self.calls += 1
        if self.calls == 1:
            raise tr.MlflowException(self.error)
        return self.client.log_inputs(*args, **kwargs)


def _tiny_h5(path: Path) -> Path:
    from dava_sim.dataset import write_dataset
    return write_dataset(path, dict(mujoco_version="3.17.0", control_hz=10, physics_dt=0.002,
                                    image_height=8, image_width=8, camera={}, config={"seed": 0},
                                    seed=0, phase_names=["neutral"]), {"train": []})


def test_a_job_that_loses_the_dataset_race_links_the_winners_row(tracking_uri: str,
                                                                   tmp_path: Path) -> None:
    """Two jobs of one sweep log the same dataset: the one whose insert lost the race (CI saw
    it through a tracking server) retries and is linked to the row the other inserted."""
    client = tr.connect(tracking_uri)
    exp = tr.get_or_create_experiment(client, "race")
    path = _tiny_h5(tmp_path / "quick.h5")
    runs = [client.create_run(exp).info.run_id for _ in range(2)]
    tr.log_dataset(client, runs[0], path, "f" * 64)
    loser = _LosesTheDatasetRace(client)
    tr.log_dataset(loser, runs[1], path, "f" * 64)
    assert loser.calls == 2
    for run_id in runs:
        (inp,) = client.get_run(run_id).inputs.dataset_inputs
        assert (inp.dataset.name, inp.dataset.digest) == ("quick", "f" * tr.DATASET_DIGEST_LEN)
    # any other failure is not retried
    other = _LosesTheDatasetRace(client, error="INVALID_PARAMETER_VALUE: bad digest")
    with pytest.raises(tr.MlflowException, match="bad digest"):
        tr.log_dataset(other, runs[1], path, "f" * 64)
    assert other.calls == 1


def test_unreachable_server_fails_fast_with_the_fix() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    with pytest.raises(tr.TrackingError, match=rf"127\.0\.0\.1:{port}.*unreachable.*mlflow server"):
        tr.connect(f"http://127.0.0.1:{port}")
    assert time.monotonic() - start < 5


def test_silent_server_times_out() -> None:
    with socket.socket() as s:  # accepts connections (backlog) but never answers
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        uri = f"http://127.0.0.1:{s.getsockname()[1]}"
        start = time.monotonic()
        with pytest.raises(tr.TrackingError, match="unreachable"):
            tr.check_tracking_uri(uri, timeout_s=0.5)
        assert time.monotonic() - start < 3


def test_plain_file_store_is_refused(tmp_path: Path) -> None:
    with pytest.raises(tr.TrackingError, match="sqlite"):
        tr.check_tracking_uri(str(tmp_path / "mlruns"))


@pytest.mark.parametrize("multirun", [False, True])
def test_dava_train_with_a_dead_server_prints_one_error_line(multirun: bool,
                                                             tmp_path: Path) -> None:
    """Like every other bad input: one `dava-train: error:` line, status 2, no traceback."""
    import os
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"http://127.0.0.1:{port}",
           "DAVA_HOME": str(tmp_path)}
    bin_dir = Path(sys.executable).parent
    args = ["--multirun", "seed=0,1"] if multirun else []
    proc = subprocess.run([str(bin_dir / "dava-train"), *args, "experiment=smoke",
                           f"hydra.run.dir={tmp_path}/run", f"hydra.sweep.dir={tmp_path}/sweep"],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("dava-train: error: MLflow tracking server") and \
        f":{port} is unreachable" in lines[0]
