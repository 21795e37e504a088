"""dava-tune in process on the smoke preset (2 epochs of Active+Layered on a tiny dataset):
a three-trial study, its resumption after an interruption, pruning, and bad input."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from dava_core.experiments import tracking as tr
from dava_core.experiments import tune
from dava_core.experiments.tune import study as tune_study

# Minutes of training or many processes: the full tier (make test-full), not make test.
pytestmark = pytest.mark.slow

STUDY = "smoke"


def _study(home: Path, name: str = STUDY) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=tune.default_storage(name, home))


def _client() -> tr.MlflowClient:
    return tr.connect(None)


def _runs(client: tr.MlflowClient, study: str = STUDY) -> tuple[object, list[object]]:
    """(parent run, trial runs by trial number) of one study."""
    exp = client.get_experiment_by_name(tune.DEFAULT_EXPERIMENT)
    runs = client.search_runs([exp.experiment_id],
                              filter_string=f"tags.`{tune.TAG_STUDY}` = '{study}'",
                              max_results=1000)
    parents = [r for r in runs if tune.TAG_PARENT not in r.data.tags]
    children = [r for r in runs if tune.TAG_PARENT in r.data.tags]
    assert len(parents) == 1, [r.info.run_name for r in parents]
    return parents[0], sorted(children, key=lambda r: int(r.data.tags[tune.TAG_TRIAL]))


def _states(study: optuna.Study) -> list[str]:
    return [t.state.name for t in sorted(study.get_trials(), key=lambda t: t.number)]


def test_three_trial_smoke_study_completes_and_reports(home: Path) -> None:
    assert tune.run(["smoke"]) == 0
    study = _study(home)
    assert _states(study) == ["COMPLETE"] * 3
    assert all(sorted(t.intermediate_values) == [0, 1] for t in study.trials)  # per epoch

    client = _client()
    parent, trials = _runs(client)
    assert parent.info.run_name == "tune-smoke" and parent.info.status == "FINISHED"
    assert [r.data.tags[tune.TAG_TRIAL] for r in trials] == ["0", "1", "2"]
    best = min(study.trials, key=lambda t: t.value)
    for t, r in zip(sorted(study.trials, key=lambda t: t.number), trials, strict=True):
        assert r.data.tags[tune.TAG_PARENT] == parent.info.run_id
        assert r.data.tags[tune.TAG_STATE] == "COMPLETE" and r.info.status == "FINISHED"
        assert t.user_attrs[tune.ATTR_RUN] == r.info.run_id
        assert float(r.data.params["trainer.lr"]) == pytest.approx(t.params["trainer.lr"])
        assert int(r.data.params["model.heads"]) == t.params["model.heads"]
        assert r.data.metrics["objective"] == pytest.approx(t.value)
        history = client.get_metric_history(r.info.run_id, tr.VAL_LOSS_JOINT)
        assert sorted(m.step for m in history) == [0, 1]
    assert parent.data.tags["best_trial"] == str(best.number)
    assert parent.data.metrics["best_value"] == pytest.approx(best.value)
    assert float(parent.data.tags["best.trainer.lr"]) == pytest.approx(best.params["trainer.lr"])

    report = home / "reports" / STUDY
    for f in ("trials.md", "trials.csv", "optimization_history.png", "param_importances.png"):
        assert (report / f).is_file() and (report / f).stat().st_size > 0, f
    md = (report / "trials.md").read_text()
    assert f"best: trial {best.number}" in md and md.count("| COMPLETE |") == 3
    assert str(home) not in md and "(under the repo)" in md  # no machine path in a report

    # The same command again: the study is done, nothing more runs.
    assert tune.run(["smoke"]) == 0
    assert len(_study(home).trials) == 3
    assert len(_runs(client)[1]) == 3


def test_interrupted_study_resumes_to_exactly_three_complete(
        home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # First run: one trial, then Ctrl-C in the middle of the second trial's training.
    calls = {"n": 0}
    real_fit = tune_study.fit_from_config

    def fit_then_interrupt(*args: object, **kwargs: object) -> object:
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(tune_study, "fit_from_config", fit_then_interrupt)
    assert tune.run(["smoke"]) == 130
    assert _states(_study(home)) == ["COMPLETE", "FAIL"]
    client = _client()
    parent, trials = _runs(client)
    assert parent.info.status == "KILLED"
    killed = trials[1]
    assert killed.info.status == "KILLED"
    assert killed.data.tags[tune.TAG_STATE] == "FAIL"
    assert killed.data.tags[tune.TAG_INTERRUPTED] == "true"

    # Re-run (spelt as in the README): the interrupted trial does not count; the study ends
    # at three complete trials.
    monkeypatch.setattr(tune_study, "fit_from_config", real_fit)
    assert tune.run(["--config-name", "tune_smoke"]) == 0
    study = _study(home)
    assert _states(study) == ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"]
    parent2, trials2 = _runs(client)
    assert parent2.info.run_id == parent.info.run_id and parent2.info.status == "FINISHED"
    assert [r.data.tags[tune.TAG_STATE] for r in trials2] == ["COMPLETE", "FAIL", "COMPLETE",
                                                             "COMPLETE"]

    # A capped run (--trials-this-run) on a bigger budget, then the rest.
    assert tune.run(["smoke", "--n-trials", "5", "--trials-this-run", "1"]) == 0
    assert _states(_study(home)).count("COMPLETE") == 4
    assert tune.run(["smoke", "--n-trials", "5"]) == 0
    assert _states(_study(home)).count("COMPLETE") == 5


def test_pruned_trial_is_pruned_in_optuna_and_mlflow(home: Path, tmp_path: Path) -> None:
    # An impossible threshold: every trial is pruned at its first validation (epoch 0).
    spec = tmp_path / "tune_prune.yaml"
    spec.write_text("""
study: prune
n_trials: 2
sampler: {name: RandomSampler, seed: 1}
pruner: {name: ThresholdPruner, upper: 1.0e-9}
overrides: [experiment=smoke, torch_threads=1]
params:
  trainer.lr: {type: float, low: 1.0e-4, high: 1.0e-2, log: true}
""")
    assert tune.run([str(spec)]) == 0
    study = _study(home, "prune")
    assert _states(study) == ["PRUNED", "PRUNED"]  # pruned trials count toward the budget
    assert all(list(t.intermediate_values) == [0] for t in study.trials)
    parent, trials = _runs(_client(), "prune")
    assert len(trials) == 2
    for r in trials:
        assert r.data.tags[tune.TAG_STATE] == "PRUNED"
        assert r.info.status == "KILLED"
        assert r.data.metrics["pruned_at_epoch"] == 0
    assert "best_trial" not in parent.data.tags
    md = (home / "reports" / "prune" / "trials.md").read_text()
    assert md.count("| PRUNED |") == 2 and "no COMPLETE trial yet" in md


def _error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        tune.main(argv)
    assert exc.value.code == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("dava-tune:")]
    assert len(err) == 1 and err[0].startswith("dava-tune: error: "), err
    return err[0]


def test_bad_input_is_one_error_before_any_trial(home: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert "unknown tune file 'nosuch'" in _error(["nosuch"], capsys)
    bad_key = tmp_path / "tune_badkey.yaml"
    bad_key.write_text("overrides: [experiment=smoke]\n"
                       "params:\n  model.nosuch: {type: int, low: 1, high: 2}\n")
    msg = _error([str(bad_key)], capsys)
    assert "params.model.nosuch" in msg and "not in" in msg
    wrong_model = tmp_path / "tune_wrong.yaml"
    wrong_model.write_text("overrides: [experiment=smoke]\n"
                           "params:\n  model.rnn_units: {type: int, low: 8, high: 16}\n")
    msg = _error([str(wrong_model)], capsys)  # a key of another model: not one of this model's
    assert "params.model.rnn_units: model.rnn_units=8 does not apply" in msg
    assert "cannot open the Optuna storage" in _error(["smoke", "--storage", "nosuchdb://x"],
                                                      capsys)
    pw = _error(["smoke", "--storage", "postgresql://me:secret@127.0.0.1:1/db"], capsys)
    assert "secret" not in pw
    unknown = tmp_path / "tune_typo.yaml"
    unknown.write_text("n_trial: 3\nparams:\n  trainer.lr: {type: float, low: 0.1, high: 1}\n")
    assert "unknown key(s) ['n_trial']" in _error([str(unknown)], capsys)
    assert not (home / "optuna").exists()  # no storage was even opened
    assert "give the tune file once" in _error(["smoke", "--config-name", "tune_smoke"], capsys)

    # Resuming a study with a changed search space is refused too.
    assert tune.run(["smoke", "--n-trials", "1"]) == 0
    capsys.readouterr()
    changed = tmp_path / "tune_changed.yaml"
    changed.write_text((tune.tune_path("smoke")).read_text().replace("high: 4", "high: 5"))
    assert "different search space" in _error([str(changed), "--study", STUDY], capsys)
    assert len(_study(home).trials) == 1


def test_overrides_and_choices() -> None:
    assert tune.merge_overrides(["model=a", "trainer.lr=1"], ["model=b"], ["+x=1"]) == \
        ["trainer.lr=1", "model=b", "+x=1"]
    p = tune.ParamSpec.parse("model.fcn_hidden", {"type": "categorical",
                                                  "choices": [[16, 16], [30, 30]]}, "t")
    assert p.choices == ("[16,16]", "[30,30]")
    assert p.override(p.choices[0]) == "model.fcn_hidden=[16,16]"
    with pytest.raises(tune.TuneError, match="log scale needs low > 0"):
        tune.ParamSpec.parse("trainer.lr", {"type": "float", "low": 0, "high": 1, "log": True},
                             "t")
    with pytest.raises(tune.TuneError, match="unknown pruner"):
        tune.make_pruner({"name": "NoSuchPruner"})


def test_every_tune_file_parses_and_its_space_composes(tmp_path: Path) -> None:
    files = sorted(Path(tune.tune_path("smoke")).parent.glob("tune_*.yaml"))
    assert {f.stem for f in files} >= {"tune_smoke", "tune_active_layered"}
    for f in files:
        spec = tune.load_spec(str(f))
        assert spec.params and spec.n_trials >= 1
        base = tune.preflight(spec, [], tmp_path, check_dataset=False)  # every bound/choice
        assert base.model.name != "expert"


def test_rollout_objective_is_maximised_with_negated_loss_for_pruning(home: Path,
                                                                      tmp_path: Path) -> None:
    spec = tmp_path / "tune_roll.yaml"
    spec.write_text("""
study: roll
n_trials: 1
direction: maximize
objective: success/rate
sampler: {name: RandomSampler, seed: 0}
overrides: [experiment=smoke, torch_threads=1, "eval.motions=[picking]", eval.trials_per_motion=1]
params:
  trainer.lr: {type: float, low: 1.0e-4, high: 1.0e-2, log: true}
""")
    assert tune.run([str(spec)]) == 0
    (trial,) = _study(home, "roll").trials
    assert trial.state.name == "COMPLETE" and 0.0 <= trial.value <= 1.0
    assert all(v < 0 for v in trial.intermediate_values.values())  # -val/loss_joint
    _, (run,) = _runs(_client(), "roll")
    assert run.data.metrics["success/picking/trials"] == 1
    assert run.data.metrics["objective"] == pytest.approx(trial.value)
    # a rollout objective chooses, so it is measured on the selection layouts, never the test ones
    assert run.data.tags["dava.layout_set"] == "selection"


def test_rollout_objective_on_the_test_layouts_is_refused_before_any_trial(
        home: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "tune_on_test.yaml"
    spec.write_text("""
study: on_test
n_trials: 1
direction: maximize
objective: success/picking/rate
overrides: [experiment=smoke, "eval.motions=[picking]", eval.layout_set=test]
params:
  trainer.lr: {type: float, low: 1.0e-4, high: 1.0e-2, log: true}
""")
    msg = _error([str(spec)], capsys)
    assert "eval.layout_set=test" in msg and "selection" in msg
    assert not (home / "optuna").exists()
    # a loss objective chooses nothing by rollouts: its config keeps the layout set it is given
    loss = tune.load_spec(str(tune.tune_path("smoke")))
    assert tune.study_overrides(loss, ["seed=1"]) == [*loss.overrides, "seed=1"]
    given = tune.study_overrides(tune.load_spec(str(spec)), [])
    assert "eval.layout_set=test" in given and "eval.layout_set=selection" not in given
    plain = tmp_path / "tune_plain.yaml"
    plain.write_text(spec.read_text().replace(", eval.layout_set=test", ""))
    assert tune.study_overrides(tune.load_spec(str(plain)), [])[0] == "eval.layout_set=selection"


def test_failing_trials_stop_the_process_and_do_not_count(
        home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args: object, **kwargs: object) -> object:
        raise RuntimeError("diverged")

    monkeypatch.setattr(tune_study, "fit_from_config", broken)
    assert tune.run(["smoke"]) == 1  # max_consecutive_failures (3) in a row
    assert _states(_study(home)) == ["FAIL"] * 3
    _, trials = _runs(_client())
    assert [r.info.status for r in trials] == ["FAILED"] * 3
    assert all("diverged" in r.data.tags[tr.TAG_ERROR] for r in trials)
