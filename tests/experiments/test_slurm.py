"""The Table I sweep through SLURM, on a real one-node cluster that the tests start
(``scripts/slurm-local``: munged, MariaDB + slurmdbd, slurmctld, slurmd on loopback ports), with
every job tracked in one MLflow server on loopback; and the faults a cluster brings.

When the Debian packages are missing and cannot be installed (not root, no apt), every test here
is skipped with the one line ``scripts/slurm-local`` printed, so a run without SLURM is never
silently green.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections import Counter
from pathlib import Path

import pandas as pd
import pytest
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
SCRIPT = dc.sweeps_dir().parent / "scripts" / "slurm-local"
EXPERIMENT = "table1-smoke"
# CPU jobs of one core: the smoke cells on this machine's node
LAUNCHER = ["hydra.launcher.gpus_per_node=null", "hydra.launcher.cpus_per_task=1",
            "hydra.launcher.mem_gb=1", "hydra.launcher.partition=local",
            "hydra.launcher.timeout_min=30", "hydra.launcher.array_parallelism=2"]
# the table test's cells: one of each kind (its CPU time is a quarter of the CI suite's budget
# with all eight)
TABLE_MODELS = ("active_layered", "vanilla_fcn", tr.EXPERT, tr.MEAN_PLAN)
TABLE_CELLS = "model=" + ",".join(TABLE_MODELS)
ONE_CELL = ["model=passive_single", "trainer.max_epochs=10", "eval.motions=[picking]",
            "eval.trials_per_motion=1", "eval.curve_every_n_epochs=0",
            "eval.attention_probe_every_n_epochs=0"]


def _free_ports(n: int) -> int:
    """The first of ``n`` consecutive free loopback ports."""
    for base in range(21000 + os.getpid() % 4000 * 4, 60000, 97):
        try:
            socks = []
            for p in range(base, base + n):
                s = socket.socket()
                s.bind(("127.0.0.1", p))
                socks.append(s)
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free loopback ports")


def _script(cmd: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(SCRIPT), cmd], env=env, capture_output=True, text=True,
                          timeout=900)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory):
    """The local cluster, up for this module; afterwards no daemon it started is left."""
    folder = tmp_path_factory.mktemp("slurm")
    env = {**os.environ, "DAVA_SLURM_DIR": str(folder), "DAVA_SLURM_PORT": str(_free_ports(4))}
    installed = _script("install", env)
    if installed.returncode == 3:
        pytest.skip(installed.stderr.strip().splitlines()[-1])
    assert installed.returncode == 0, installed.stderr
    t0 = time.perf_counter()
    up = _script("up", env)
    if up.returncode != 0:
        _script("down", env)
        pytest.fail(f"scripts/slurm-local up failed: {up.stderr}")
    print(f"\nlocal SLURM cluster up in {time.perf_counter() - t0:.1f} s")
    pids = [int(p.read_text()) for p in folder.glob("*.pid")]
    yield {"SLURM_CONF": str(folder / "slurm.conf"), "PATH": f"{os.environ['PATH']}:/usr/sbin"}
    down = _script("down", env)
    assert down.returncode == 0, down.stderr
    left = [p for p in pids if _alive(p)]
    assert not left, f"daemons left running: {left}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its parent) is not running
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split(") ")[-1][0] != "Z"


class Server:
    """``mlflow server`` on a loopback port with its own sqlite store and artifact folder."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.port = folder, _free_ports(1)
        self.uri = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Server:
        self.folder.mkdir(parents=True, exist_ok=True)
        log = open(self.folder / "server.log", "wb")  # noqa: SIM115 - the server's lifetime
        self.proc = subprocess.Popen(
            [str(BIN / "mlflow"), "server", "--host", "127.0.0.1", "--port", str(self.port),
             "--workers", "1", "--backend-store-uri", f"sqlite:///{self.folder / 'mlflow.db'}",
             "--artifacts-destination", str(self.folder / "artifacts")],
            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, (self.folder / "server.log").read_text()[-2000:]
            try:
                with urllib.request.urlopen(f"{self.uri}/health", timeout=2) as r:
                    if r.status == 200:
                        return self
            except OSError:
                time.sleep(0.5)
        raise AssertionError(f"mlflow server at {self.uri} did not answer within 120 s")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=30)

    def client(self) -> tr.MlflowClient:
        return tr.connect(self.uri)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory):
    s = Server(tmp_path_factory.mktemp("mlflow")).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def home(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A DAVA_HOME with the smoke dataset."""
    from dava_sim.collect import CollectConfig, collect

    h = tmp_path_factory.mktemp("home")
    collect(CollectConfig(out=h / "data" / "smoke.h5", limit=1, val_per_motion=1,
                          image_size=32), progress=False)
    return h


def _env(home: Path, cluster: dict[str, str]) -> dict[str, str]:
    env = {**os.environ, **cluster, "DAVA_HOME": str(home), "MUJOCO_GL": "egl",
           "HYDRA_FULL_ERROR": "0"}
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def _sweep_args(uri: str, *overrides: str, config: str = "table1_slurm",
                experiment: str = EXPERIMENT) -> list[str]:
    launcher = LAUNCHER if config == "table1_slurm" else []
    return [str(BIN / "dava-train"), "--multirun", "--config-dir", str(dc.sweeps_dir()),
            "--config-name", config, "experiment=smoke", "seed=0", f"tracking.uri={uri}",
            f"tracking.experiment={experiment}", *launcher, *overrides]


def _run(args: list[str], env: dict[str, str], cwd: Path, timeout: float = 900
         ) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _runs(client: tr.MlflowClient, experiment: str) -> list:
    exp = client.get_experiment_by_name(experiment)
    return client.search_runs([exp.experiment_id]) if exp else []


def _report(uri: str, experiment: str, out: Path, env: dict[str, str], cwd: Path) -> pd.DataFrame:
    done = _run([str(BIN / "dava-report"), "--experiment", experiment, "--tracking-uri", uri,
                 "--out", str(out)], env, cwd, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return pd.read_csv(out / experiment / "success_rates.csv")


def _jobs(env: dict[str, str]) -> list[str]:
    """Ids of this cluster's jobs that are pending or running."""
    out = subprocess.run(["squeue", "-h", "-o", "%i"], env=env, capture_output=True, text=True,
                         check=True).stdout
    return out.split()


def _state(job: str, env: dict[str, str]) -> str:
    out = subprocess.run(["sacct", "-n", "-X", "-P", "-o", "State", "-j", job], env=env,
                         capture_output=True, text=True, check=True).stdout
    return out.strip().splitlines()[0] if out.strip() else ""


def _launch(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.Popen[str]:
    """A sweep started in the background (its stderr kept for the assertions)."""
    return subprocess.Popen(args, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def _assert_the_one_run_finished(client: tr.MlflowClient, experiment: str, run_id: str) -> None:
    """The experiment's only run is ``run_id``, FINISHED, with each of ONE_CELL's 10 epochs
    logged once (a resumed run neither lost nor repeated one)."""
    (run,) = _runs(client, experiment)
    assert run.info.run_id == run_id and run.info.status == "FINISHED"
    steps = sorted({m.step for m in client.get_metric_history(run_id, "train/loss")})
    assert steps == list(range(10))


def _show(job: str, env: dict[str, str]) -> str:
    return subprocess.run(["scontrol", "show", "job", job], env=env, capture_output=True,
                          text=True, check=True).stdout


def _settled(job: str, env: dict[str, str], timeout: float = 120) -> str:
    """``scontrol show job`` once the job has left the RUNNING and COMPLETING states."""
    deadline = time.monotonic() + timeout
    while True:
        shown = _show(job, env)
        state = next((f for f in shown.split() if f.startswith("JobState=")), "")
        settled = state not in ("JobState=RUNNING", "JobState=COMPLETING", "JobState=CONFIGURING")
        if settled or time.monotonic() > deadline:
            return shown
        time.sleep(0.5)


def _wait_for_epoch(client: tr.MlflowClient, experiment: str, proc: subprocess.Popen,
                    timeout: float = 300) -> str:
    """The run id of the experiment's first run, once it has logged a training epoch."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        runs = _runs(client, experiment)
        if runs and client.get_metric_history(runs[0].info.run_id, "train/loss"):
            return runs[0].info.run_id
        time.sleep(1)
    raise AssertionError(f"no epoch logged within {timeout} s")


def test_the_table_sweep_through_slurm_gives_the_local_table(
        cluster: dict[str, str], server: Server, home: Path, tmp_path: Path) -> None:
    """Smoke-preset cells of each kind (a model of the proposed family, a baseline, the expert
    and the blind reference) as SLURM jobs through submitit: every cell FINISHED exactly once
    in the one server all jobs reach, and dava-report gives the table of the same cells swept
    locally (joblib, sqlite). All eight cells of the table are swept locally by test_e2e."""
    env = _env(home, cluster)
    t0 = time.perf_counter()
    done = _run(_sweep_args(server.uri, TABLE_CELLS), env, home)
    wall = time.perf_counter() - t0
    assert done.returncode == 0, done.stderr[-4000:]
    print(f"\nsmoke sweep through SLURM ({len(TABLE_MODELS)} cells, 2 jobs at a time): "
          f"{wall:.0f} s")
    runs = _runs(server.client(), EXPERIMENT)
    assert Counter((r.data.tags["dava.model"], r.info.status) for r in runs) == Counter(
        {(m, "FINISHED"): 1 for m in TABLE_MODELS})
    # the local sweep of the same cells, in a store of its own
    local_uri = f"sqlite:///{tmp_path / 'local.db'}"
    local = _run(_sweep_args(local_uri, TABLE_CELLS, config="table1"), env, home)
    assert local.returncode == 0, local.stderr[-4000:]
    cluster_table = _report(server.uri, EXPERIMENT, tmp_path / "cluster", env, home)
    local_table = _report(local_uri, EXPERIMENT, tmp_path / "local", env, home)
    pd.testing.assert_frame_equal(cluster_table, local_table)


def test_a_cancelled_job_resumes_when_the_sweep_is_resubmitted(
        cluster: dict[str, str], server: Server, home: Path) -> None:
    env = _env(home, cluster)
    args = _sweep_args(server.uri, *ONE_CELL, experiment="slurm-cancel")
    proc = _launch(args, env, home)
    client = server.client()
    try:
        run_id = _wait_for_epoch(client, "slurm-cancel", proc)
        (job,) = _jobs(env)
        subprocess.run(["scancel", job], env=env, check=True)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0  # the launcher reports the cancelled job
    assert _state(job, env).startswith("CANCELLED")
    epochs_before = len(client.get_metric_history(run_id, "train/loss"))
    assert 0 < epochs_before < 10
    again = _run(args, env, home)
    assert again.returncode == 0, again.stderr[-4000:]
    _assert_the_one_run_finished(client, "slurm-cancel", run_id)


def test_a_job_signalled_before_its_time_limit_is_requeued_and_resumes(
        cluster: dict[str, str], server: Server, home: Path) -> None:
    """SLURM warns a job before its time limit with the signal submitit asks for (USR2,
    ``--signal=USR2@signal_delay_s``); submitit then requeues it (``max_num_timeout``). The
    test sends that signal itself once an epoch is logged: a real 1-minute limit sends it within
    seconds of the start (SLURM's timer resolution), before submitit can catch it."""
    env = _env(home, cluster)
    args = _sweep_args(server.uri, *ONE_CELL, "hydra.launcher.max_num_timeout=2",
                       experiment="slurm-requeue")
    proc = _launch(args, env, home)
    client = server.client()
    try:
        run_id = _wait_for_epoch(client, "slurm-requeue", proc)
        (job,) = _jobs(env)
        subprocess.run(["scancel", "--signal=USR2", job], env=env, check=True)
        # SLURM holds a requeued job for two minutes (its begin time); release it at once
        deadline = time.monotonic() + 120
        while "Restarts=1" not in _show(job, env):
            assert time.monotonic() < deadline, "the job was not requeued within 120 s"
            time.sleep(0.5)
        subprocess.run(["scontrol", "update", f"jobid={job}", "StartTime=now"], env=env,
                       check=True)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-4000:]
    # the sweep returns once submitit has read the job's result file; SLURM may still show the
    # job RUNNING or COMPLETING for a few seconds after (its epilog, the accounting update)
    shown = _settled(job, env)
    fields = [f for f in shown.split() if f.startswith(("JobState=", "Restarts="))]
    assert "Restarts=1" in fields and "JobState=COMPLETED" in fields, fields
    _assert_the_one_run_finished(client, "slurm-requeue", run_id)


def test_two_submissions_of_one_sweep_train_each_cell_once(
        cluster: dict[str, str], server: Server, home: Path) -> None:
    env = _env(home, cluster)
    args = _sweep_args(server.uri, "model=passive_single,expert", "trainer.max_epochs=3",
                       "eval.motions=[picking]", "eval.trials_per_motion=1",
                       experiment="slurm-twice")
    procs = [_launch(args, env, home) for _ in range(2)]
    errs = [p.communicate(timeout=900)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e[-2000:] for e in errs]
    runs = _runs(server.client(), "slurm-twice")
    assert Counter((r.data.tags["dava.model"], r.info.status) for r in runs) == Counter(
        {("passive_single", "FINISHED"): 1, ("expert", "FINISHED"): 1})


def test_a_job_whose_tracking_server_is_down_fails_with_one_line(
        cluster: dict[str, str], home: Path, tmp_path: Path) -> None:
    """The server answers when the sweep is submitted and is gone when the job starts (held
    for 20 s by ``--begin``): the job's log has one ``dava-train: error:`` line naming the
    server, and SLURM records the job FAILED."""
    env = _env(home, cluster)
    doomed = Server(tmp_path / "mlflow").start()
    args = _sweep_args(doomed.uri, *ONE_CELL, "+hydra.launcher.additional_parameters.begin=now+20",
                       experiment="slurm-down")
    proc = _launch(args, env, home)
    try:
        deadline = time.monotonic() + 120
        while not _jobs(env):
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            assert time.monotonic() < deadline, "the sweep submitted no job within 120 s"
            time.sleep(0.5)
        (job,) = _jobs(env)
        doomed.stop()
        _, err = proc.communicate(timeout=300)
    finally:
        doomed.stop()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0 and doomed.uri in err  # the launcher shows the job's line
    assert _state(job, env) == "FAILED"
    logs = list(home.glob(f"multirun/table1_slurm/smoke/*/.submitit/{job}/{job}_0_log.err"))
    assert len(logs) == 1
    lines = [ln for ln in logs[0].read_text().splitlines() if "dava-train: error:" in ln]
    assert len(lines) == 1 and doomed.uri in lines[0], logs[0].read_text()[-3000:]
    assert "Traceback" not in logs[0].read_text()
