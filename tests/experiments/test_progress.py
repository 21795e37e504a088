"""``dava-progress``: epochs, rate, time left, the success curve and stale runs, from a real
sqlite MLflow store."""

from __future__ import annotations

from pathlib import Path

from dava_core.experiments import progress
from dava_core.experiments import tracking as tr
from mlflow.entities import Metric

T0 = 1_800_000_000_000  # ms


def _run(client, exp: str, seed: int, epochs: int, s_per_epoch: float, *,
         resumed_from: int | None = None, curve: tuple[int, int, int] | None = None):
    run = client.create_run(exp, start_time=T0, tags={tr.TAG_MODEL: "active_layered",
                                                      tr.TAG_SEED: str(seed),
                                                      tr.TAG_LEVER: "baseline"})
    rid = run.info.run_id
    client.log_param(rid, "trainer.max_epochs", "100")
    metrics = [Metric("train/loss", 1.0 / (e + 1), int(T0 + (e + 1) * s_per_epoch * 1000), e)
               for e in range(epochs)]
    if resumed_from is not None:  # the resumed fit logs its epochs again, later
        late = T0 + (epochs + 50) * s_per_epoch * 1000
        metrics += [Metric("train/loss", 0.5, int(late + i * s_per_epoch * 1000), e)
                    for i, e in enumerate(range(resumed_from, epochs))]
    metrics.append(Metric(tr.VAL_LOSS_JOINT, 3e-3, T0, epochs - 1))
    if curve:
        metrics += [Metric(f"val_success/{m}/count", float(k), T0, 49)
                    for m, k in zip(progress.CURVE_MOTIONS, curve, strict=True)]
    client.log_batch(rid, metrics=metrics)
    return rid


def test_progress_of_running_finished_and_stale_runs(tmp_path: Path, capsys) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = tr.connect(uri)
    exp = client.create_experiment("lev", artifact_location=(tmp_path / "a").as_uri())
    live = _run(client, exp, 0, 20, 30.0, curve=(3, 5, 1))
    dead = _run(client, exp, 1, 5, 30.0)  # stopped after epoch 5
    done = _run(client, exp, 2, 100, 30.0)
    client.set_terminated(done, "FINISHED")
    resumed = _run(client, exp, 3, 30, 30.0, resumed_from=20)
    now = T0 + 21 * 30_000  # just after the live run's 20th epoch; the dead one stopped long ago
    rows = {r.seed: r for r in progress.store_progress(client, ["lev"], now_ms=now)}
    assert set(rows) == {"0", "1", "3"}  # RUNNING only by default
    r0 = rows["0"]
    assert (r0.run_id, r0.epochs_done, r0.max_epochs) == (live, 20, 100)
    assert abs(r0.s_per_epoch - 30.0) < 1e-6 and abs(r0.eta_s - 80 * 30.0) < 1e-3
    assert r0.curve == "3/5/1 @49" and not r0.stale
    assert abs(r0.train_loss - 1 / 20) < 1e-9 and r0.val_loss_joint == 3e-3
    # logged nothing for far longer than ten epochs: the process is gone
    assert rows["1"].run_id == dead and rows["1"].stale and rows["1"].eta_s is None
    # a resumed fit: epochs counted once, the newest value of a step counts
    assert rows["3"].epochs_done == 30 and rows["3"].train_loss == 0.5
    every = progress.store_progress(client, ["lev"], include_done=True, now_ms=now)
    assert {r.run_id for r in every} == {live, dead, done, resumed}
    text = progress.format_table(every)
    assert len(text.splitlines()) == 5 and "stale" in text and "FINISHED" in text
    assert progress.main(["--tracking-uri", uri]) == 0
    out = capsys.readouterr().out
    assert live[:8] in out and done[:8] not in out


def test_a_pause_does_not_inflate_the_rate(tmp_path: Path) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = tr.connect(uri)
    exp = client.create_experiment("lev", artifact_location=(tmp_path / "a").as_uri())
    run = client.create_run(exp, start_time=T0, tags={tr.TAG_MODEL: "active_layered",
                                                      tr.TAG_SEED: "0"})
    client.log_param(run.info.run_id, "trainer.max_epochs", "100")
    pause_ms = 2 * 3600 * 1000  # stopped for two hours after epoch 15
    client.log_batch(run.info.run_id, metrics=[
        Metric("train/loss", 1.0, int(T0 + (e + 1) * 30_000 + (pause_ms if e > 15 else 0)), e)
        for e in range(20)])
    now = T0 + 21 * 30_000 + pause_ms
    (row,) = progress.store_progress(client, ["lev"], now_ms=now)
    assert abs(row.s_per_epoch - 30.0) < 1e-6 and abs(row.eta_s - 80 * 30.0) < 1e-3
    assert not row.stale


def test_progress_names_an_unknown_experiment(tmp_path: Path, capsys) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    tr.connect(uri).create_experiment("present", artifact_location=(tmp_path / "a").as_uri())
    assert progress.main(["--tracking-uri", uri, "--experiment", "absent"]) == 2
    err = capsys.readouterr().err
    assert "'absent'" in err and "present" in err
    assert progress.main(["--tracking-uri", uri]) == 0
    assert "no RUNNING runs" in capsys.readouterr().out
