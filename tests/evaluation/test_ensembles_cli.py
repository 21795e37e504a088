"""``dava-ensembles``: an experiment's fits as disjoint ensembles, tracked for a table, with the
references; resumable; bad input refused before any trial. A real sqlite store and real
rollouts of the tiny checkpoint."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from dava_core.experiments import tracking as tr
from dava_core.experiments.ensembles_cli import main
from dava_core.experiments.report import load_runs, select_runs


def _store(tmp_path: Path, tiny_checkpoint: Path, make_store,
           params: dict[str, str] | None = None) -> tuple[str, Path, dict[str, str]]:
    """Experiment ``fits``: active_layered seeds 3, 0, 2, 1 (FINISHED), one FAILED seed 4, and
    an evaluation run of seed 0 (``dava.source_run``): only the four fits are members."""
    uri, data, client, exp = make_store(tmp_path, "fits")
    ids = {}
    for seed, status, extra in ((3, "FINISHED", {}), (0, "FINISHED", {}), (2, "FINISHED", {}),
                                (1, "FINISHED", {}), (4, "FAILED", {}),
                                (0, "FINISHED", {tr.TAG_SOURCE_RUN: "x"})):
        run = client.create_run(exp, tags={tr.TAG_MODEL: "active_layered",
                                           tr.TAG_SEED: str(seed), **extra})
        client.log_param(run.info.run_id, "data.path", str(data))
        for k, v in (params or {}).items():
            client.log_param(run.info.run_id, k, v)
        client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
        client.set_terminated(run.info.run_id, status=status)
        if not extra and status == "FINISHED":
            ids[str(seed)] = run.info.run_id
    return uri, data, ids


SMALL = ["--motions", "picking", "--trials", "1", "--horizon", "2"]


def _count_reads(client, reads: list[str]):
    """``client`` with ``get_run`` appending each run id it reads to ``reads``."""
    real_get_run = client.get_run
    client.get_run = lambda run_id: reads.append(run_id) or real_get_run(run_id)
    return client


def test_fits_become_disjoint_ensembles_with_the_references_and_a_rerun_skips_them(
        tiny_checkpoint, checkpoint_store, tmp_path: Path, capsys) -> None:
    uri, data, ids = _store(tmp_path, tiny_checkpoint, checkpoint_store)
    out = tmp_path / "eval"
    args = ["--experiment", "fits", "--size", "2", "--tracking-uri", uri, "--out", str(out),
            *SMALL]
    assert main(args) == 0
    client = tr.connect(uri)
    runs = load_runs(client, "fits-ensemble2")
    ens = runs[runs["ensemble_seeds"] != ""]
    assert sorted(ens["ensemble_seeds"]) == ["0,1", "2,3"]
    assert sorted(ens["seed"]) == [0, 2]
    sources = {tuple(s.split()) for s in ens["source_run"]}
    assert sources == {(ids["0"], ids["1"]), (ids["2"], ids["3"])}
    assert sorted(runs["model"]) == ["active_layered", "active_layered", "expert", "mean_plan"]
    assert (runs["status"] == "FINISHED").all() and (runs["layout_set"] == "test").all()
    used, _ = select_runs(runs)  # the report's table takes the ensembles as two seeds
    assert sorted(used[used["model"] == "active_layered"]["seed"]) == [0, 2]
    assert (out / "active_layered" / "ensemble-s2" / "trials.csv").is_file()
    assert "dava-report --experiment fits-ensemble2" in capsys.readouterr().err

    assert main(args) == 0  # everything is tracked already: nothing runs again
    err = capsys.readouterr().err
    assert err.count("skipped, already tracked") == 2 and "reference" not in err
    assert len(load_runs(client, "fits-ensemble2")) == 4

    # seed 0 retrained (another commit's fit): its ensemble is not the tracked one, so the
    # track is refused before any trial instead of skipping it or mixing the two
    exp = client.get_experiment_by_name("fits").experiment_id
    run = client.create_run(exp, tags={tr.TAG_MODEL: "active_layered", tr.TAG_SEED: "0"})
    client.log_param(run.info.run_id, "data.path", str(data))
    client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
    client.set_terminated(run.info.run_id, status="FINISHED")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "already holds 1 ensemble(s) of other fits" in err and "seeds 0,1" in err
    assert "--track" in err and "skipped" not in err
    assert len(load_runs(client, "fits-ensemble2")) == 4


def test_a_lever_is_selected_and_tagged_and_bad_input_is_refused_first(
        tiny_checkpoint, checkpoint_store, tmp_path: Path, capsys) -> None:
    uri, data, ids = _store(tmp_path, tiny_checkpoint, checkpoint_store)
    client = tr.connect(uri)
    out = tmp_path / "eval"
    base = ["--experiment", "fits", "--tracking-uri", uri, "--out", str(out), *SMALL]
    for bad, message in ((["--size", "3"], "multiple of 3"),
                         (["--size", "2", "--models", "vanilla_fcn"], "no FINISHED fits"),
                         (["--size", "2", "--lever", "nope"], "tagged 'nope'"),
                         (["--size", "2", "--data", str(tmp_path / "no.h5")], "no such dataset"),
                         (["--size", "2", "--experiment", "absent"], "no experiment 'absent'")):
        assert main([*base, *bad]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()
    assert client.get_experiment_by_name("fits-ensemble3") is None
    assert client.get_experiment_by_name("fits-ensemble2") is None

    for seed in ("0", "1"):
        client.set_tag(ids[seed], tr.TAG_LEVER, "lev")
    assert main([*base, "--size", "2", "--lever", "lev", "--layout-set", "selection",
                 "--track", "levers", "--no-references"]) == 0
    assert "the table: dava-report --experiment levers --levers\n" in capsys.readouterr().err
    (run,) = client.search_runs([client.get_experiment_by_name("levers").experiment_id])
    tags = run.data.tags
    assert (tags[tr.TAG_LEVER], tags[tr.TAG_ENSEMBLE_SEEDS]) == ("lev_ensemble2", "0,1")
    assert tags[tr.TAG_LAYOUT_SET] == "selection"


def test_the_ensembles_are_evaluated_with_the_members_protocol(tiny_checkpoint,
                                                              checkpoint_store,
                                                              tmp_path: Path, capsys) -> None:
    """No --motions / --trials / --horizon: the members' eval.* parameters (a smoke table's
    two trials of picking, its horizon margin) make the ensembles' protocol; members that
    disagree are refused."""
    protocol = {"eval.motions": '["picking"]', "eval.trials_per_motion": "2",
                "eval.seed": "1000", "eval.horizon_margin": "0.05"}
    uri, data, ids = _store(tmp_path, tiny_checkpoint, checkpoint_store, protocol)
    out = tmp_path / "eval"
    args = ["--experiment", "fits", "--size", "2", "--tracking-uri", uri, "--out", str(out),
            "--no-references"]
    assert main(args) == 0
    client = tr.connect(uri)
    runs = load_runs(client, "fits-ensemble2")
    assert (runs["success/picking/trials"] == 2).all()
    assert "success/dragging/trials" not in runs
    trials = pd.read_csv(out / "active_layered" / "ensemble-s0" / "trials.csv")
    assert (trials["steps"] == 3).all()  # round(0.05 x 60 frames)

    other = tmp_path / "other"
    other.mkdir()
    # the same fits, and two more evaluated with another protocol
    uri2, _, _ = _store(other, tiny_checkpoint, checkpoint_store, protocol)
    client2 = tr.connect(uri2)
    run = client2.create_run(client2.get_experiment_by_name("fits").experiment_id,
                             tags={tr.TAG_MODEL: "active_layered", tr.TAG_SEED: "9"})
    client2.log_param(run.info.run_id, "eval.trials_per_motion", "5")
    client2.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
    client2.set_terminated(run.info.run_id, status="FINISHED")
    run = client2.create_run(client2.get_experiment_by_name("fits").experiment_id,
                             tags={tr.TAG_MODEL: "active_layered", tr.TAG_SEED: "8"})
    client2.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
    client2.set_terminated(run.info.run_id, status="FINISHED")
    assert main(["--experiment", "fits", "--size", "2", "--tracking-uri", uri2, "--data",
                 str(data), "--out", str(other / "eval")]) == 2
    assert "different eval.trials_per_motion" in capsys.readouterr().err


def test_the_run_cache_reads_each_run_once_and_passes_the_rest_through(
        tiny_checkpoint, checkpoint_store, tmp_path: Path) -> None:
    uri, _, ids = _store(tmp_path, tiny_checkpoint, checkpoint_store)
    reads: list[str] = []
    cached = tr.RunCache(_count_reads(tr.connect(uri), reads))
    first = cached.get_run(ids["0"])
    assert cached.get_run(ids["0"]) is first and reads == [ids["0"]]
    assert cached.get_run(ids["1"]).info.run_id == ids["1"] and len(reads) == 2
    assert cached.get_experiment_by_name("fits").name == "fits"  # not cached, passed through


def test_a_whole_call_reads_each_member_run_once(tiny_checkpoint, checkpoint_store,
                                                 tmp_path: Path, monkeypatch) -> None:
    """The checks and every ensemble's evaluation share one cached client: dava-eval is called
    as a library function with it, not through a command line that connects anew."""
    uri, _, ids = _store(tmp_path, tiny_checkpoint, checkpoint_store)
    reads: list[str] = []
    real_connect = tr.connect
    monkeypatch.setattr(tr, "connect", lambda *a, **kw: _count_reads(real_connect(*a, **kw),
                                                                     reads))
    assert main(["--experiment", "fits", "--size", "2", "--tracking-uri", uri, "--out",
                 str(tmp_path / "eval"), "--no-references", *SMALL]) == 0
    members = [reads.count(r) for r in ids.values()]
    assert members == [1, 1, 1, 1], members
