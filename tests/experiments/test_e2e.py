"""The pipeline end to end with the real ``dava-train`` (no stand-ins): collection, the smoke
sweep of all six models plus the expert (real training, real MuJoCo rollouts), the report;
re-running the finished sweep; a failed job among good ones; a killed and resumed run; bad
configs. Every process gets its own ``DAVA_HOME``, so the repository's store is never touched.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from dava_core.experiments import cells
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from omegaconf import OmegaConf

BIN = Path(sys.executable).parent
SMOKE_TRIALS = 2
EXPERIMENT = "table1-smoke"
SWEEP = ["--multirun", "--config-dir", str(dc.sweeps_dir()), "--config-name", "table1",
         "experiment=smoke", "seed=0"]
EXPECTED_ARTIFACTS = {"config/resolved_config.yaml", "checkpoints/last.ckpt", "eval/trials.csv",
                      "eval/metrics.json"}


def _env(home: Path) -> dict[str, str]:
    env = {**os.environ, "DAVA_HOME": str(home), "MUJOCO_GL": "egl", "HYDRA_FULL_ERROR": "0"}
    env.pop("MLFLOW_TRACKING_URI", None)
    return env


def _train(args: list[str], home: Path, timeout: float = 400) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "dava-train"), *args], env=_env(home), cwd=home,
                          capture_output=True, text=True, timeout=timeout)


def _collect_smoke(home: Path) -> Path:
    """The smoke preset's tiny dataset (one train + one val episode per motion, 32x32)."""
    from dava_sim.collect import CollectConfig, collect

    return collect(CollectConfig(out=home / "data" / "smoke.h5", limit=1, val_per_motion=1,
                                 image_size=32), progress=False)


def _artifacts(client: tr.MlflowClient, run_id: str) -> set[str]:
    found: set[str] = set()
    stack: list[str | None] = [None]
    while stack:
        for info in client.list_artifacts(run_id, stack.pop()):
            (stack.append(info.path) if info.is_dir else found.add(info.path))
    return found


def _cells(sweep_dir: Path) -> dict[str, str]:
    """``{<model>-s<seed>: skip|resume|new}`` of one multirun (job folders ``<num>_<cell>``)."""
    return {f.parent.name.split("_", 1)[1]: f.read_text().split()[0]
            for f in sweep_dir.glob("*/cell.txt")}


def _newest_sweep(home: Path) -> Path:
    return sorted((home / "multirun" / "table1" / "smoke").iterdir())[-1]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Collect, sweep (6 models + expert, seed 0, joblib 2 jobs) and report, once."""
    home = tmp_path_factory.mktemp("smoke_home")
    t0 = time.perf_counter()
    _collect_smoke(home)
    sweep = _train(SWEEP, home)
    assert sweep.returncode == 0, sweep.stderr[-4000:]
    report = subprocess.run([str(BIN / "dava-report"), "--experiment", EXPERIMENT],
                            env=_env(home), cwd=home, capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr[-3000:]
    wall = time.perf_counter() - t0
    print(f"\nsmoke pipeline (collect + sweep of 7 cells + report): {wall:.0f} s")
    return {"home": home, "sweep_dir": _newest_sweep(home), "wall_s": wall,
            "sweep_stderr": sweep.stderr,
            "client": tr.connect(f"sqlite:///{home / 'mlruns' / 'mlflow.db'}")}


@pytest.mark.slow
def test_smoke_pipeline_table_and_runs(smoke: dict[str, object]) -> None:
    home, client = Path(str(smoke["home"])), smoke["client"]
    assert isinstance(client, tr.MlflowClient)
    table = pd.read_csv(home / "reports" / EXPERIMENT / "success_rates.csv", index_col=0)
    assert list(table.columns) == ["Active+Layered", "Vanilla FCN", "FCN Attention",
                                   "Active+Single", "Passive+Layered", "Passive+Single", "Expert",
                                   "Blind (mean plan)"]
    assert list(table.index) == ["Picking (close object)", "Dragging (distant object)",
                                 "Consecutive"]
    for value in table.to_numpy().ravel():
        k, n = str(value).split(";")[0].strip().split("/")
        assert int(n) == SMOKE_TRIALS and 0 <= int(k) <= SMOKE_TRIALS, value
    md = (home / "reports" / EXPERIMENT / "success_rates.md").read_text()
    assert "## Provenance" in md and "smoke" in md
    sweep_dir = Path(str(smoke["sweep_dir"]))
    assert len([p for p in sweep_dir.iterdir() if p.is_dir()]) == len(dc.sweep_models())
    for model in dc.sweep_models():  # each job's own Hydra record and log (a worker runs several)
        (job,) = sweep_dir.glob(f"*_{cells.run_name(model, 0)}")
        assert f"model={model}" in (job / ".hydra" / "overrides.yaml").read_text()
        log = (job / "train_app.log").read_text()
        seeded = log.count("Seed set to")
        assert seeded == (0 if model in dc.REFERENCES else 1), (job.name, seeded)  # its own only
        assert "litlogger" not in log, job.name  # no third-party adverts
        # one line per message: Lightning's records once, in Hydra's format
        assert log.count("GPU available: False") == (0 if model in dc.REFERENCES else 1), job.name
        assert "INFO: " not in log, job.name
    # nor on the terminal, and no warning from a library about its own use of torch
    terminal = str(smoke["sweep_stderr"])
    assert "INFO: " not in terminal and "litlogger" not in terminal
    assert "LeafSpec" not in terminal

    exp = client.get_experiment_by_name(EXPERIMENT).experiment_id
    runs = {r.info.run_name: r for r in client.search_runs([exp])}
    assert sorted(runs) == sorted(cells.run_name(m, 0) for m in dc.sweep_models())
    for name, run in runs.items():
        assert run.info.status == "FINISHED", (name, run.data.tags.get(tr.TAG_ERROR))
        tags, metrics = run.data.tags, run.data.metrics
        assert tags[tr.TAG_PRESET] == "smoke" and tags[tr.TAG_SWEEP] == "table1"
        assert len(tags[tr.TAG_DATASET_CHECKSUM]) == 64 and tags[tr.TAG_GIT_COMMIT]
        for motion in tr.MOTIONS:
            assert metrics[tr.success_metric(motion, "trials")] == SMOKE_TRIALS
            k = metrics[tr.success_metric(motion, "count")]
            assert k == int(k) and 0 <= k <= SMOKE_TRIALS
            assert metrics[tr.success_metric(motion, "rate")] == k / SMOKE_TRIALS
            # every failed trial is counted under exactly one reason
            failed = sum(v for key, v in metrics.items() if key.startswith(f"failure/{motion}/"))
            assert failed == SMOKE_TRIALS - k
        # the MLflow UI's Dataset column: the HDF5 file, its checksum as the digest
        (used,) = run.inputs.dataset_inputs
        assert used.dataset.name == "smoke" and used.dataset.source_type == "local"
        assert used.dataset.digest == tags[tr.TAG_DATASET_CHECKSUM][:tr.DATASET_DIGEST_LEN]
        assert run.data.params["model.name"] == run.data.tags[tr.TAG_MODEL]
        assert run.data.params["torch_threads"] == str(dc.threads_per_job(2))
        arts = _artifacts(client, run.info.run_id)
        if name.startswith(dc.EXPERT):
            assert arts == EXPECTED_ARTIFACTS - {"checkpoints/last.ckpt"}
            continue
        if name.startswith(dc.MEAN_PLAN):  # what it replayed, for dava-generalise
            assert arts == EXPECTED_ARTIFACTS - {"checkpoints/last.ckpt"} | {
                "plans/mean_plan.npz"}
            continue
        assert arts == EXPECTED_ARTIFACTS
        history = client.get_metric_history(run.info.run_id, tr.VAL_LOSS_JOINT)
        assert [m.step for m in history] == [0, 1]  # per epoch, smoke = 2 epochs
        assert [m.step for m in client.get_metric_history(run.info.run_id, "train/loss")] == [0, 1]
        for motion in tr.MOTIONS:  # the success curve: the smoke preset evaluates every epoch
            curve = client.get_metric_history(run.info.run_id, f"val_success/{motion}/rate")
            assert [m.step for m in curve] == [0, 1]
            assert all(m.value in (0.0, 1.0) for m in curve)  # 1 trial per motion
        # where the heads look, every epoch: every model with attention coordinates
        probe = client.get_metric_history(run.info.run_id, "attention/object_r2")
        if name.startswith("vanilla_fcn"):
            assert probe == []
        else:
            assert [m.step for m in probe] == [0, 1]
            assert all(m.value <= 1.0 for m in probe)
            heads = metrics["attention/heads_on_scene"]
            assert heads == int(heads) and 0 <= heads <= 4


@pytest.mark.slow
def test_attention_roles_of_the_smoke_models(smoke: dict[str, object], tmp_path: Path) -> None:
    """dava-roles: Table II for every model with attention, from the runs' checkpoints."""
    home = Path(str(smoke["home"]))

    def roles(*extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(BIN / "dava-roles"), "--experiment", EXPERIMENT, *extra],
                              env=_env(home), cwd=home, capture_output=True, text=True,
                              timeout=300)

    done = roles("--data", str(home / "data" / "smoke.h5"), "--trials", "1")
    assert done.returncode == 0, done.stderr[-3000:]
    frame = pd.read_csv(home / "reports" / EXPERIMENT / "attention_roles.csv")
    attention_models = sorted(set(dc.sweep_models()) - {"vanilla_fcn", *dc.REFERENCES})
    assert sorted(frame["model"].unique()) == attention_models
    for (_, source), rows in frame.groupby(["model", "source"]):
        assert list(rows["head"]) == [0, 1, 2, 3], source
    assert set(frame["source"]) == {"demonstrations (teacher-forced)",
                                    "closed loop (test layouts)"}
    assert set(frame["kind"]) <= {"appearance", "role", "-"}
    md = (home / "reports" / EXPERIMENT / "attention_roles.md").read_text()
    assert "role-based heads" in md and "## Provenance" in md
    # another dataset than the one the runs trained on is refused, naming the fix
    other = _collect_other(tmp_path)
    bad = roles("--data", str(other))
    assert bad.returncode == 2 and bad.stderr.startswith("dava-roles: error:")
    assert "checksum differs" in bad.stderr and "--data" in bad.stderr


@pytest.mark.slow
def test_generalisation_of_the_smoke_models(smoke: dict[str, object], tmp_path: Path) -> None:
    """dava-generalise: a tracked run per (model, condition) linked to its source run, the
    table with every model and the expert; a second call reuses the finished results."""
    home = Path(str(smoke["home"]))

    def generalise() -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(BIN / "dava-generalise"), "--experiment", EXPERIMENT,
                               "--trials", "1", "--conditions", "tool:rake", "relocation",
                               "--quiet"], env=_env(home), cwd=home, capture_output=True,
                              text=True, timeout=600)

    done = generalise()
    assert done.returncode == 0, done.stderr[-3000:]
    frame = pd.read_csv(home / "reports" / EXPERIMENT / "generalisation.csv")
    assert sorted(frame["model"].unique()) == sorted(dc.sweep_models())
    assert set(frame["condition"]) == {"tool:rake", "relocation"} and set(frame["n"]) == {1}
    # the relocation row has a reference that can succeed: the expert re-plans the drag
    expert = frame[(frame.model == dc.EXPERT) & (frame.condition == "relocation")]
    assert expert["k"].tolist() == [1]
    client = smoke["client"]
    assert isinstance(client, tr.MlflowClient)
    exp = client.get_experiment_by_name(f"{EXPERIMENT}-generalisation").experiment_id
    runs = client.search_runs([exp])
    assert len(runs) == 2 * len(dc.sweep_models())
    sources = {r.info.run_id for r in client.search_runs(
        [client.get_experiment_by_name(EXPERIMENT).experiment_id])}
    for run in runs:
        assert run.info.status == "FINISHED" and run.data.tags["dava.source_run"] in sources
        assert run.data.metrics["success/dragging/trials"] == 1
    md = (home / "reports" / EXPERIMENT / "generalisation.md").read_text()
    assert "relocation after the drag" in md and "Expert" in md and "## Provenance" in md
    commits = {r.data.tags[tr.TAG_GIT_COMMIT] for r in runs}
    assert all(f"`{c}`" in md for c in commits)  # the report names its runs' commits
    again = generalise()
    assert again.returncode == 0, again.stderr[-3000:]
    assert len(client.search_runs([exp])) == 2 * len(dc.sweep_models())  # reused, not rerun
    md = (home / "reports" / EXPERIMENT / "generalisation.md").read_text()
    assert all(f"`{c}`" in md for c in commits)  # reused runs keep their commits


def _collect_other(tmp_path: Path) -> Path:
    from dava_sim.collect import CollectConfig, collect

    return collect(CollectConfig(out=tmp_path / "other.h5", limit=1, val_per_motion=0,
                                 image_size=32, seed=5, motions=("picking",)), progress=False)


@pytest.mark.slow
def test_rerunning_the_finished_sweep_trains_nothing(smoke: dict[str, object]) -> None:
    home, client = Path(str(smoke["home"])), smoke["client"]
    assert isinstance(client, tr.MlflowClient)
    again = _train(SWEEP, home)
    assert again.returncode == 0, again.stderr[-3000:]
    sweep_dir = _newest_sweep(home)
    assert sweep_dir != smoke["sweep_dir"]
    assert _cells(sweep_dir) == {cells.run_name(m, 0): "skip" for m in dc.sweep_models()}
    assert not list(sweep_dir.glob("*/checkpoints"))
    exp = client.get_experiment_by_name(EXPERIMENT).experiment_id
    assert len(client.search_runs([exp])) == len(dc.sweep_models())


def _layouts_file(path: Path, valid: bool) -> Path:
    from dava_sim.layouts import sample_test_layouts, save_layouts

    lay = sample_test_layouts("picking", 1, seed=7)[0]
    if not valid:
        lay.object_x = 5.0  # far off the table
    save_layouts(path, [lay])
    return path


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
    first = _train(args, tmp_path)
    assert first.returncode != 0 and "outside the reachable workspace" in first.stderr
    client = tr.connect(f"sqlite:///{tmp_path / 'mlruns' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("failing").experiment_id
    runs = sorted(client.search_runs([exp]), key=lambda r: r.info.start_time)
    assert [r.info.status for r in runs] == ["FAILED", "FINISHED"]
    assert "outside the reachable workspace" in runs[0].data.tags[tr.TAG_ERROR]
    assert runs[1].data.metrics["success/picking/trials"] == 1

    _layouts_file(bad, valid=True)  # same path, same config: the same cell
    second = _train(args, tmp_path)
    assert second.returncode == 0, second.stderr[-3000:]
    statuses = sorted(r.info.status for r in client.search_runs([exp]))
    assert statuses == ["FAILED", "FINISHED", "FINISHED"]
    actions = sorted(f.read_text().split()[0]
                     for f in (tmp_path / "multirun").glob("table1/smoke/*/*/cell.txt"))
    assert actions == ["new", "new", "new", "skip"]


@pytest.mark.slow
def test_killed_run_resumes_into_the_same_run(tmp_path: Path) -> None:
    _collect_smoke(tmp_path)
    epochs = 8
    args = ["experiment=smoke", "model=passive_single", f"trainer.max_epochs={epochs}",
            "eval.motions=[picking]", "eval.trials_per_motion=1", "eval.horizon_margin=0.2",
            "eval.record_videos=1"]
    proc = subprocess.Popen([str(BIN / "dava-train"), *args], env=_env(tmp_path), cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    db = tmp_path / "mlruns" / "mlflow.db"
    deadline = time.monotonic() + 240
    try:  # kill once epoch 0 is logged: its checkpoint was saved before its metrics
        while True:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < deadline, "no epoch logged within 240 s"
            time.sleep(0.2)
            if not db.exists():
                continue
            client = tr.connect(f"sqlite:///{db}")
            exp_ = client.get_experiment_by_name("dava-smoke")
            runs = client.search_runs([exp_.experiment_id]) if exp_ else []
            if runs and client.get_metric_history(runs[0].info.run_id, "train/loss"):
                break
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # as an OOM killer or a lost node would
        proc.wait()
    exp = client.get_experiment_by_name("dava-smoke").experiment_id
    (killed,) = client.search_runs([exp])
    assert killed.info.status == "RUNNING"
    done_before = len(client.get_metric_history(killed.info.run_id, "train/loss"))
    assert done_before < epochs

    resumed = _train(args, tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert f"resuming run {killed.info.run_id}" in resumed.stderr
    # resuming into the run's own checkpoint folder is the point, not a warning
    assert "exists and is not empty" not in resumed.stderr
    (run,) = client.search_runs([exp])
    assert run.info.run_id == killed.info.run_id and run.info.status == "FINISHED"
    assert _artifacts(client, run.info.run_id) == EXPECTED_ARTIFACTS | {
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
    small = _collect_smoke(tmp_path)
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
    procs = {name: subprocess.Popen([str(BIN / "dava-train"), *over], env=_env(tmp_path),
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
    _collect_smoke(tmp_path)
    out = tmp_path / "one-folder"
    hold = ("import sys, time; from pathlib import Path; "
            "from dava_core.experiments.output_dir import claim_output_dir; "
            "claim_output_dir(Path(sys.argv[1])); print('claimed', flush=True); time.sleep(120)")
    holder = subprocess.Popen([sys.executable, "-c", hold, str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "claimed"
        proc = _train(["experiment=smoke", f"hydra.run.dir={out}"], tmp_path, timeout=180)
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
