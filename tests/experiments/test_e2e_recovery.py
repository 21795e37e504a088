"""Recovery end to end, through the real ``dava-train``: a failed job among good ones and the
re-run of only it, a killed run resumed into the same MLflow run, bad configs refused before any
work, and an output folder in use refused. Each test has its own ``DAVA_HOME``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from e2e_support import BIN, EXPECTED_ARTIFACTS, collect_smoke, list_artifacts, run_train, smoke_env
from omegaconf import OmegaConf


def _layouts_file(path: Path, valid: bool) -> Path:
    from dava_sim.layouts import sample_test_layouts, save_layouts

    lay = sample_test_layouts("picking", 1, seed=7)[0]
    if not valid:
        lay.object_x = 5.0  # far off the table
    save_layouts(path, [lay])
    return path


def _wait_for_epochs(proc: subprocess.Popen, db: Path, experiment: str, n_runs: int,
                     timeout_s: float = 240) -> tuple[tr.MlflowClient, object]:
    """Poll ``db`` until ``experiment`` has ``n_runs`` runs that each logged an epoch (a run's
    checkpoint is saved before its metrics); the client and the experiment. Fails if ``proc``
    exits or ``timeout_s`` passes first."""
    deadline = time.monotonic() + timeout_s
    while True:
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, f"{n_runs} run(s) did not log an epoch in {timeout_s} s"
        time.sleep(0.2)
        if not db.exists():
            continue
        client = tr.connect(f"sqlite:///{db}")
        exp = client.get_experiment_by_name(experiment)
        runs = client.search_runs([exp.experiment_id]) if exp else []
        if len(runs) == n_runs and all(client.get_metric_history(r.info.run_id, "train/loss")
                                       for r in runs):
            return client, exp


@pytest.mark.slow
def test_failed_job_is_failed_and_the_next_runs_then_only_it_reruns(tmp_path: Path) -> None:
    """Jobs in order (one at a time): a held-out layout set with an object off the table
    (the rollout raises), then the seeded layouts. Fixing the file and re-running the same
    command re-runs only the failed cell."""
    bad = _layouts_file(tmp_path / "held_out.yaml", valid=False)
    args = ["--multirun", "--config-dir", str(dc.sweeps_dir()), "--config-name", "table1",
            "experiment=smoke", "model=expert", "seed=0", f"eval.layouts={bad},null",
            "eval.motions=[picking]", "eval.trials_per_motion=1", "eval.horizon_margin=0.2",
            "hydra.launcher.n_jobs=1", "tracking.experiment=failing"]
    first = run_train(args, tmp_path)
    assert first.returncode != 0 and "outside the reachable workspace" in first.stderr
    client = tr.connect(f"sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("failing").experiment_id
    runs = sorted(client.search_runs([exp]), key=lambda r: r.info.start_time)
    assert [r.info.status for r in runs] == ["FAILED", "FINISHED"]
    assert "outside the reachable workspace" in runs[0].data.tags[tr.TAG_ERROR]
    assert runs[1].data.metrics["success/picking/trials"] == 1

    _layouts_file(bad, valid=True)  # same path, same config: the same cell
    second = run_train(args, tmp_path)
    assert second.returncode == 0, second.stderr[-3000:]
    statuses = sorted(r.info.status for r in client.search_runs([exp]))
    assert statuses == ["FAILED", "FINISHED", "FINISHED"]
    actions = sorted(f.read_text().split()[0]
                     for f in (tmp_path / "multirun").glob("table1/smoke/*/*/cell.txt"))
    assert actions == ["new", "new", "new", "skip"]


@pytest.mark.slow
def test_killed_run_resumes_into_the_same_run(tmp_path: Path) -> None:
    collect_smoke(tmp_path)
    epochs = 8
    args = ["experiment=smoke", "model=passive_single", f"trainer.max_epochs={epochs}",
            "eval.motions=[picking]", "eval.trials_per_motion=1", "eval.horizon_margin=0.2",
            "eval.record_videos=1"]
    proc = subprocess.Popen([str(BIN / "dava-train"), *args], env=smoke_env(tmp_path), cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:  # kill once epoch 0 is logged: its checkpoint was saved before its metrics
        client, _ = _wait_for_epochs(proc, tmp_path / "mlruns" / "mlflow.db", "dava-smoke", 1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # as an OOM killer or a lost node would
        proc.wait()
    exp = client.get_experiment_by_name("dava-smoke").experiment_id
    (killed,) = client.search_runs([exp])
    assert killed.info.status == "RUNNING"
    done_before = len(client.get_metric_history(killed.info.run_id, "train/loss"))
    assert done_before < epochs

    resumed = run_train(args, tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resuming run {killed.info.run_id}" in resumed.stderr
    # resuming into the run's own checkpoint folder is the point, not a warning
    assert "exists and is not empty" not in resumed.stderr
    (run,) = client.search_runs([exp])
    assert run.info.run_id == killed.info.run_id and run.info.status == "FINISHED"
    assert list_artifacts(client, run.info.run_id) == EXPECTED_ARTIFACTS | {
        "eval/videos/picking_trial000.mp4"}
    steps = sorted({m.step for m in client.get_metric_history(run.info.run_id, "train/loss")})
    assert steps == list(range(epochs))
    # Hydra's record of the run, written by dava-train once it owns the folder
    folder = Path(run.data.tags["dava.train_dir"])
    assert (folder / ".hydra" / "overrides.yaml").read_text().count("model=passive_single") == 1
    assert "hydra" not in OmegaConf.load(folder / ".hydra" / "config.yaml")
    assert OmegaConf.load(folder / ".hydra" / "hydra.yaml").hydra.job.name == "train_app"
    assert "Seed set to" in (folder / "train_app.log").read_text()
    import torch

    ckpt = torch.load(Path(run.data.tags["dava.train_dir"]) / "checkpoints" / "last.ckpt",
                      map_location="cpu", weights_only=False)
    assert ckpt["epoch"] + 1 == epochs or ckpt["epoch"] == epochs


@pytest.mark.slow
def test_bad_configs_exit_non_zero_with_their_message(tmp_path: Path) -> None:
    """The four start-up errors of the issue, through the real entry point, in parallel."""
    small = collect_smoke(tmp_path)
    cases = {
        "unknown model": (["model=bogus"], "Could not find 'model/bogus'"),
        "negative epochs": (["trainer.max_epochs=-3"],
                            "dava-train: error: trainer.max_epochs must be a positive number "
                            "of epochs, got -3"),
        "image size": ([f"data.path={small}"],
                       "dava-train: error: data.image_height x data.image_width is 64x64 but "
                       f"dataset {small} holds 32x32 images"),
        "missing dataset": (["data.path=/nonexistent/tooluse.h5"],
                            "dava-train: error: dataset file /nonexistent/tooluse.h5 does not "
                            "exist"),
    }
    procs = {name: subprocess.Popen([str(BIN / "dava-train"), *over], env=smoke_env(tmp_path),
                                    cwd=tmp_path, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, (over, _) in cases.items()}
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=180)
        assert proc.returncode != 0, name
        assert cases[name][1] in err, (name, err[-2000:])
        if name != "unknown model":
            assert proc.returncode == 2 and err.count("dava-train: error:") == 1
            assert "Traceback" not in err
    assert not list(tmp_path.glob("outputs/*/*/*/checkpoints"))
    db = tmp_path / "mlruns" / "mlflow.db"
    if db.exists():
        client = tr.connect(f"sqlite:///{db}")
        assert all(not client.search_runs([e.experiment_id])
                   for e in client.search_experiments())


@pytest.mark.slow
def test_output_folder_of_a_live_run_is_refused(tmp_path: Path) -> None:
    """Two runs given one folder (as two launched in the same second are): the second exits
    with one error naming the folder, before it records a run or writes its files there."""
    collect_smoke(tmp_path)
    out = tmp_path / "one-folder"
    hold = ("import sys, time; from pathlib import Path; "
            "from dava_core.experiments.output_dir import claim_output_dir; "
            "claim_output_dir(Path(sys.argv[1])); print('claimed', flush=True); time.sleep(120)")
    holder = subprocess.Popen([sys.executable, "-c", hold, str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "claimed"
        proc = run_train(["experiment=smoke", f"hydra.run.dir={out}"], tmp_path, timeout=180)
    finally:
        holder.kill()
        holder.wait()
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.count("dava-train: error:") == 1 and "Traceback" not in proc.stderr
    assert f"output folder {out} is in use by another dava-train" in proc.stderr
    # nothing is written into the owner's folder, not even Hydra's record of the run
    assert {p.name for p in out.iterdir()} == {"owner.txt"}
    db = tmp_path / "mlruns" / "mlflow.db"
    if db.exists():
        client = tr.connect(f"sqlite:///{db}")
        assert all(not client.search_runs([e.experiment_id])
                   for e in client.search_experiments())


def _group_alive(pgid: int) -> list[int]:
    """Pids of the live (not zombie) processes of process group ``pgid``."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(stat.parent.name))
    return alive


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="reads /proc")
def test_a_sweeps_workers_stop_when_its_parent_is_killed(tmp_path: Path) -> None:
    """``kill PID`` of a multirun's parent alone (not its process group): the joblib workers
    notice and stop within the watcher's 30 s grace, and their runs are not left FINISHED or
    with a live owner: KILLED (stopped at a batch) or RUNNING with a stale heartbeat, both
    resumed by the next dava-train."""
    collect_smoke(tmp_path)
    args = ["--multirun", "--config-dir", str(dc.sweeps_dir()), "--config-name", "table1",
            "experiment=smoke", "model=passive_single", "seed=0,1", "trainer.max_epochs=500",
            "hydra.launcher.n_jobs=2", "torch_threads=1", "tracking.experiment=orphans"]
    proc = subprocess.Popen([str(BIN / "dava-train"), *args], env=smoke_env(tmp_path),
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:  # both workers training: each run has an epoch logged
        client, exp_ = _wait_for_epochs(proc, tmp_path / "mlruns" / "mlflow.db", "orphans", 2)
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, as `kill -9 PID` would
        proc.wait()
        t0 = time.monotonic()
        while _group_alive(proc.pid) and time.monotonic() - t0 < 60:
            time.sleep(0.3)
        left = _group_alive(proc.pid)
        assert not left, f"processes {left} outlived the sweep's parent by 60 s"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    runs = client.search_runs([exp_.experiment_id])
    assert {r.info.status for r in runs} <= {"KILLED", "RUNNING"}
    assert all(len(client.get_metric_history(r.info.run_id, "train/loss")) < 500 for r in runs)
