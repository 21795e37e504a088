"""Several checkpoints run as one policy (``EnsemblePolicy``, ``dava-eval --run-id A B ...``)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from dava_core.evaluation.ensemble import EnsemblePolicy
from dava_core.evaluation.policy import ModelPolicy, load_module, load_policy
from dava_core.experiments.evaluate_cli import main

J = 8


def _perturbed(ckpt: Path, seed: int) -> ModelPolicy:
    """The checkpoint's model with its weights moved by seeded noise: another member."""
    module = load_module(ckpt)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    return ModelPolicy(module)


def _inputs(steps: int, batch: int = 2) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(0)
    return [(rng.integers(0, 256, (batch, 32, 32, 3), dtype=np.uint8),
             rng.uniform(-0.5, 0.5, (batch, J)).astype(np.float32)) for _ in range(steps)]


@pytest.mark.parametrize("reduce", ["mean", "median"])
def test_ensemble_command_is_the_members_reduced_joint_by_joint(tiny_checkpoint,
                                                                reduce: str) -> None:
    """Each member keeps its own recurrent state: the ensemble's command at every step is the
    mean (median) of what each member, run alone on the same inputs, commands."""
    seeds = (1, 2, 3)
    alone = [_perturbed(tiny_checkpoint, s) for s in seeds]
    ensemble = EnsemblePolicy([_perturbed(tiny_checkpoint, s) for s in seeds], reduce=reduce)
    for p in (*alone, ensemble):
        p.reset(2)
    spread = 0.0
    for image, joint in _inputs(4):
        each = np.stack([p.step(image, joint)[0] for p in alone]).astype(np.float64)
        got, info = ensemble.step(image, joint)
        want = each.mean(0) if reduce == "mean" else np.median(each, 0)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
        assert got.dtype == np.float32 and got.shape == (2, J)
        assert "coords" in info and info["coords"].shape[:1] == (2,)
        spread = max(spread, float(np.ptp(each, 0).max()))
    assert spread > 1e-3  # the members differ, so the reduction is what was tested


def test_ensemble_refuses_what_it_cannot_combine(tiny_checkpoint) -> None:
    one = load_policy(tiny_checkpoint)
    with pytest.raises(ValueError, match="at least 2 members"):
        EnsemblePolicy([one])
    with pytest.raises(ValueError, match="valid: mean, median"):
        EnsemblePolicy([one, load_policy(tiny_checkpoint)], reduce="max")
    with pytest.raises(ValueError, match="joint_feedback < 1"):
        EnsemblePolicy([one, load_policy(tiny_checkpoint, joint_feedback=0.5)])


def test_dava_eval_ensemble_of_identical_members_equals_the_model(tiny_checkpoint,
                                                                  tmp_path: Path) -> None:
    """Through the simulator: an ensemble of one model's weights twice (two files) commands
    what the model alone does, trial for trial."""
    twin = tmp_path / "twin.ckpt"
    shutil.copy(tiny_checkpoint, twin)
    common = ["--motions", "picking", "--trials", "2", "--horizon", "8", "--videos", "0",
              "--quiet", "--threads", "1"]
    assert main(["--checkpoint", str(tiny_checkpoint), *common, "--out",
                 str(tmp_path / "one")]) == 0
    assert main(["--checkpoint", str(tiny_checkpoint), str(twin), *common, "--out",
                 str(tmp_path / "two"), "--ensemble-reduce", "median"]) == 0
    one, two = (pd.read_csv(tmp_path / d / "trials.csv") for d in ("one", "two"))
    cols = [c for c in one.columns if c not in ("wall_s", "video")]
    pd.testing.assert_frame_equal(one[cols], two[cols])


def test_dava_eval_ensemble_bad_input_is_refused_before_any_trial(tiny_checkpoint,
                                                                 tmp_path: Path,
                                                                 capsys) -> None:
    common = ["--motions", "picking", "--trials", "1", "--horizon", "2", "--videos", "0",
              "--quiet"]
    out = tmp_path / "eval"
    assert main(["--checkpoint", str(tiny_checkpoint), str(tiny_checkpoint), *common,
                 "--out", str(out)]) == 2
    assert "given twice" in capsys.readouterr().err
    twin = tmp_path / "twin.ckpt"
    shutil.copy(tiny_checkpoint, twin)
    assert main(["--checkpoint", str(tiny_checkpoint), str(twin), *common, "--out", str(out),
                 "--joint-feedback", "0.5"]) == 2
    assert "--joint-feedback with an ensemble" in capsys.readouterr().err
    assert not out.exists()


def test_tracked_ensemble_names_its_members_and_refuses_mixed_models(tiny_checkpoint,
                                                                    checkpoint_store,
                                                                    tmp_path: Path,
                                                                    capsys) -> None:
    """--track of an ensemble: the members' model, the smallest member seed as its seed, the
    members' seeds and runs as tags, the reduction; runs of two models are refused first."""
    from dava_core.experiments import tracking as tr
    from dava_core.experiments.report import lever_frame, lever_training_frame, load_runs

    uri, data, client, exp = checkpoint_store(tmp_path, "src")
    runs = []
    for seed, model in ((4, "active_layered"), (2, "active_layered"), (5, "vanilla_fcn")):
        run = client.create_run(exp, tags={tr.TAG_MODEL: model, tr.TAG_SEED: str(seed),
                                           tr.TAG_GIT_COMMIT: f"c{seed}"})
        client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
        runs.append(run.info.run_id)
    common = ["--layout-set", "selection", "--data", str(data), "--motions", "picking",
              "--trials", "1", "--horizon", "2", "--videos", "0", "--quiet",
              "--tracking-uri", uri, "--track", "lev", "--lever", "ensemble_2"]
    out = tmp_path / "mixed"
    assert main(["--run-id", runs[0], runs[2], *common, "--out", str(out)]) == 2
    assert "differ in dava.model" in capsys.readouterr().err
    assert not out.exists()
    assert main(["--run-id", runs[0], runs[1], *common, "--out", str(tmp_path / "ok"),
                 "--ensemble-reduce", "median"]) == 0
    (run,) = client.search_runs([client.get_experiment_by_name("lev").experiment_id])
    tags = run.data.tags
    assert (tags[tr.TAG_MODEL], tags[tr.TAG_SEED]) == ("active_layered", "2")
    assert tags[tr.TAG_ENSEMBLE_SEEDS] == "2,4"
    assert tags["dava.source_run"] == f"{runs[0]} {runs[1]}"
    assert tags["dava.ensemble_reduce"] == "median"
    assert tags[tr.TAG_SOURCE_COMMIT] == "c2 c4"  # where the members were trained
    runs_frame = load_runs(client, "lev")
    frame = lever_frame(runs_frame)
    assert lever_training_frame(runs_frame, frame)["seeds"].tolist() == ["{2,4}"]
    assert frame[["lever", "model", "seeds"]].values.tolist() == [["ensemble_2",
                                                                    "active_layered", "{2,4}"]]


def test_ensemble_size_evaluates_disjoint_ensembles_ordered_by_seed(tiny_checkpoint,
                                                                   checkpoint_store,
                                                                   tmp_path: Path,
                                                                   capsys) -> None:
    """--ensemble-size 2 over four runs (seeds given out of order): two ensembles, seeds {1,3}
    and {5,7}, each its own output folder and tracked run; bad sizes and a run of another model
    are refused before any trial."""
    from dava_core.experiments import tracking as tr

    uri, data, client, exp = checkpoint_store(tmp_path, "src")
    runs = {}
    for seed, model in ((5, "active_layered"), (1, "active_layered"), (7, "active_layered"),
                        (3, "active_layered"), (9, "vanilla_fcn")):
        run = client.create_run(exp, tags={tr.TAG_MODEL: model, tr.TAG_SEED: str(seed)})
        client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
        runs[seed] = run.info.run_id
    common = ["--layout-set", "selection", "--data", str(data), "--motions", "picking",
              "--trials", "1", "--horizon", "2", "--videos", "0", "--quiet",
              "--tracking-uri", uri, "--track", "lev", "--lever", "ens2"]
    out = tmp_path / "eval"
    four = [runs[s] for s in (5, 1, 7, 3)]
    for bad, message in (([*four[:3]], "multiple of 2"),
                         ([*four[:3], runs[9]], "differ in dava.model")):
        assert main(["--run-id", *bad, "--ensemble-size", "2", *common, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    assert main(["--run-id", *four, "--ensemble-size", "1", *common, "--out", str(out)]) == 2
    assert "at least 2 members" in capsys.readouterr().err
    assert not out.exists()
    assert client.get_experiment_by_name("lev") is None  # nothing recorded

    assert main(["--run-id", *four, "--ensemble-size", "2", *common, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ensemble-s1", "ensemble-s5"]
    assert all((out / d / "trials.csv").is_file() for d in ("ensemble-s1", "ensemble-s5"))
    tracked = client.search_runs([client.get_experiment_by_name("lev").experiment_id])
    assert sorted((r.data.tags[tr.TAG_SEED], r.data.tags[tr.TAG_ENSEMBLE_SEEDS],
                   r.data.tags["dava.source_run"]) for r in tracked) == [
        ("1", "1,3", f"{runs[1]} {runs[3]}"), ("5", "5,7", f"{runs[5]} {runs[7]}")]


def test_each_evaluates_every_run_alone_and_refuses_a_repeated_seed_first(tiny_checkpoint,
                                                                          checkpoint_store,
                                                                          tmp_path: Path,
                                                                          capsys) -> None:
    """--each over runs of two models: one evaluation and one tracked run per source run, in
    <out>/<model>-s<seed>/, each tagged with its own source run (not an ensemble); two runs of
    one model and seed, or --each with --ensemble-size, are refused before any trial."""
    from dava_core.experiments import tracking as tr

    uri, data, client, exp = checkpoint_store(tmp_path, "src")
    runs = {}
    for seed, model in ((2, "active_layered"), (0, "active_layered"), (0, "vanilla_fcn"),
                        (2, "active_layered")):
        run = client.create_run(exp, tags={tr.TAG_MODEL: model, tr.TAG_SEED: str(seed)})
        client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
        runs.setdefault((model, seed), []).append(run.info.run_id)
    common = ["--layout-set", "selection", "--data", str(data), "--motions", "picking",
              "--trials", "1", "--horizon", "2", "--videos", "0", "--quiet",
              "--tracking-uri", uri, "--track", "lev", "--lever", "base"]
    out = tmp_path / "eval"
    (a2, a2_again), (a0,), (v0,) = (runs[("active_layered", 2)], runs[("active_layered", 0)],
                                    runs[("vanilla_fcn", 0)])
    for argv, message in (([a2, a0, a2_again, "--each"], "more than one run of active_layered "
                                                          "seed 2"),
                          ([a2, a0, "--each", "--ensemble-size", "2"], "not both")):
        assert main(["--run-id", *argv, *common, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists() and client.get_experiment_by_name("lev") is None

    assert main(["--run-id", a2, v0, a0, "--each", *common, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["active_layered-s0", "active_layered-s2",
                                                     "vanilla_fcn-s0"]
    assert all((out / d / "trials.csv").is_file() for d in os.listdir(out))
    tracked = client.search_runs([client.get_experiment_by_name("lev").experiment_id])
    assert sorted((r.data.tags[tr.TAG_MODEL], r.data.tags[tr.TAG_SEED],
                   r.data.tags["dava.source_run"], r.data.tags.get(tr.TAG_ENSEMBLE_SEEDS, ""),
                   r.data.tags[tr.TAG_LEVER]) for r in tracked) == sorted([
        ("active_layered", "0", a0, "", "base"), ("active_layered", "2", a2, "", "base"),
        ("vanilla_fcn", "0", v0, "", "base")])


def test_runs_of_an_experiment_resolve_to_its_newest_fits_of_the_lever_asked(
        tiny_checkpoint, checkpoint_store, tmp_path: Path, capsys) -> None:
    """--runs-of E: the newest FINISHED training run per model and seed (no tracked
    evaluation, no superseded fit), narrowed by --models/--fit-seeds/--of-lever; a model and seed
    fitted under two levers, a missing seed, or a narrowing flag without --runs-of are refused
    before any trial."""
    from dava_core.experiments import tracking as tr

    uri, data, client, exp = checkpoint_store(tmp_path, "fits")

    def fit(model: str, seed: int, lever: str, source: str = "") -> str:
        tags = {tr.TAG_MODEL: model, tr.TAG_SEED: str(seed), tr.TAG_LEVER: lever,
                **({tr.TAG_SOURCE_RUN: source} if source else {})}
        run = client.create_run(exp, tags=tags)
        if not source:
            client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
        client.set_terminated(run.info.run_id, status="FINISHED")
        return run.info.run_id

    old_a2 = fit("active_layered", 2, "L")
    a0, a2, v0 = fit("active_layered", 0, "L"), fit("active_layered", 2, "L"), \
        fit("vanilla_fcn", 0, "L")
    fit("active_layered", 0, "M")
    fit("active_layered", 1, "L", source=a0)  # a tracked evaluation: owns no checkpoint
    common = ["--runs-of", "fits", "--layout-set", "selection", "--data", str(data),
              "--motions", "picking", "--trials", "1", "--horizon", "2", "--videos", "0",
              "--quiet", "--tracking-uri", uri]
    out = tmp_path / "eval"
    for extra, message in ((["--models", "active_layered"], "several levers ('L', 'M')"),
                           (["--of-lever", "L", "--fit-seeds", "0", "1"],
                            "no finished fit of active_layered seed 1, vanilla_fcn seed 1")):
        assert main([*common, *extra, "--each", "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--run-id", a0, "--models", "active_layered"])
    assert "narrow --runs-of" in capsys.readouterr().err
    assert not out.exists()

    assert main([*common, "--of-lever", "L", "--each", "--out", str(out), "--track", "lev",
                 "--lever", "base"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["active_layered-s0", "active_layered-s2",
                                                     "vanilla_fcn-s0"]
    tracked = client.search_runs([client.get_experiment_by_name("lev").experiment_id])
    sources = sorted(r.data.tags["dava.source_run"] for r in tracked)
    assert sources == sorted([a0, a2, v0]) and old_a2 not in sources
