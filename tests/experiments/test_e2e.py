"""The pipeline end to end with the real ``dava-train`` (no stand-ins), on one smoke sweep
shared by the tests of this file: collection, the sweep of all six models plus the expert and
the blind reference (real training, real MuJoCo rollouts), the report, Table II, the
generalisation tests, and re-running the finished sweep. Recovery from failed, killed and
refused runs: ``test_e2e_recovery.py`` (a file of its own, so that pytest-xdist runs it beside
this one)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest
from dava_core.experiments import cells
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from e2e_support import (
    BIN,
    EXPECTED_ARTIFACTS,
    EXPERIMENT,
    SMOKE_TRIALS,
    SWEEP,
    cell_actions,
    collect_smoke,
    list_artifacts,
    newest_sweep,
    run_train,
    smoke_env,
)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Collect, sweep (6 models + expert, seed 0, joblib 2 jobs) and report, once."""
    home = tmp_path_factory.mktemp("smoke_home")
    t0 = time.perf_counter()
    collect_smoke(home)
    sweep = run_train(SWEEP, home)
    assert sweep.returncode == 0, sweep.stderr[-4000:]
    report = subprocess.run([str(BIN / "dava-report"), "--experiment", EXPERIMENT],
                            env=smoke_env(home), cwd=home, capture_output=True, text=True,
                            timeout=120)
    assert report.returncode == 0, report.stderr[-3000:]
    wall = time.perf_counter() - t0
    print(f"\nsmoke pipeline (collect + sweep of 7 cells + report): {wall:.0f} s")
    return {"home": home, "sweep_dir": newest_sweep(home), "wall_s": wall,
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
        arts = list_artifacts(client, run.info.run_id)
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
                              env=smoke_env(home), cwd=home, capture_output=True, text=True,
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
                               "--quiet"], env=smoke_env(home), cwd=home, capture_output=True,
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
    again = run_train(SWEEP, home)
    assert again.returncode == 0, again.stderr[-3000:]
    sweep_dir = newest_sweep(home)
    assert sweep_dir != smoke["sweep_dir"]
    assert cell_actions(sweep_dir) == {cells.run_name(m, 0): "skip" for m in dc.sweep_models()}
    assert not list(sweep_dir.glob("*/checkpoints"))
    exp = client.get_experiment_by_name(EXPERIMENT).experiment_id
    assert len(client.search_runs([exp])) == len(dc.sweep_models())
