"""The evaluation protocol's three layout sets (training, selection, test): drawn from different
seeds, no layout shared, the success curve's layouts the first of the selection set, and every
entry point (the Hydra config, dava-eval) taking the set by name with a clear error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dava_core.evaluation.layout_sets import (
    LAYOUT_SETS,
    layout_set,
    layout_set_seed,
    selection_layouts,
)
from dava_core.evaluation.success_curve import SuccessCurveCallback
from dava_core.experiments.evaluate_cli import main as eval_main
from dava_sim.collect import CollectConfig, collect
from dava_sim.dataset import read_dataset
from dava_sim.layouts import MIN_TEST_DISTANCE, MOTIONS, Layout, training_layouts

EVAL_SEED = 1000  # eval.seed of conf/eval/default.yaml: the committed tables' test set
COLLECTION_SEEDS = (0, 1)  # the paper's dataset and the quick dataset (make collect: --seed 1)


def _positions(layouts: list) -> np.ndarray:
    """(n, 4): object x, y and first tool x, y of each layout."""
    return np.array([[lay.object_x, lay.object_y, lay.tools[0].x, lay.tools[0].y]
                     for lay in layouts])


@pytest.mark.parametrize("collection_seed", COLLECTION_SEEDS)
def test_selection_and_test_sets_are_disjoint_and_from_different_seeds(
        collection_seed: int) -> None:
    test = layout_set("test", 30, eval_seed=EVAL_SEED, collection_seed=collection_seed)
    sel = layout_set("selection", 30, eval_seed=EVAL_SEED, collection_seed=collection_seed)
    seeds = {(name, m): layout_set_seed(name, m, eval_seed=EVAL_SEED,
                                        collection_seed=collection_seed)
             for name in LAYOUT_SETS for m in MOTIONS}
    assert len(set(seeds.values())) == len(seeds), seeds  # six sampler seeds, all different
    for m in MOTIONS:
        a, b = _positions(test[m]), _positions(sel[m])
        assert len(a) == len(b) == 30
        # no selection layout is a test layout: every pair differs by at least 1 mm somewhere
        gap = np.abs(a[:, None, :] - b[None, :, :]).max(-1)
        assert gap.min() > 1e-3, m
        # both keep away from the trained object positions of the motion
        trained = _positions(training_layouts(m))[:, :2]
        for pos in (a, b):
            d = np.linalg.norm(pos[:, None, :2] - trained[None], axis=-1)
            assert d.min() >= MIN_TEST_DISTANCE - 1e-9, m


def test_selection_set_holds_the_val_split_and_the_success_curve_layouts(
        tmp_path: Path) -> None:
    """The dataset's val episodes and the curve's trials are the selection set's first layouts
    (one sampler, drawn in order); no training episode stands at one of them."""
    path = collect(CollectConfig(out=tmp_path / "d.h5", seed=1, limit=2, val_per_motion=2,
                                 image_size=32, jitter=0.03), progress=False)
    sel = selection_layouts(1, 30)
    curve = SuccessCurveCallback(5, trials_per_motion=10, collection_seed=1)
    data = read_dataset(path)
    for m in MOTIONS:
        np.testing.assert_array_equal(_positions(curve.layouts[m]), _positions(sel[m][:10]))
        val = [Layout.from_dict(ep.layout) for ep in data.splits["val"] if ep.motion == m]
        np.testing.assert_allclose(_positions(val), _positions(sel[m][:2]))
        train = _positions([Layout.from_dict(ep.layout) for ep in data.splits["train"]
                            if ep.motion == m])
        gap = np.abs(train[:, None, :] - _positions(sel[m])[None]).max(-1)
        assert gap.min() > 1e-3, m


def test_unknown_layout_set_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown layout set 'validation'; valid: test, "
                                         "selection"):
        layout_set("validation", 3, eval_seed=0, collection_seed=0)


def test_dava_eval_selection_needs_a_dataset(capsys: pytest.CaptureFixture[str],
                                             tmp_path: Path) -> None:
    assert eval_main(["--expert", "--layout-set", "selection", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "give --data DATASET" in err and err.count("\n") == 1
    assert eval_main(["--expert", "--layout-set", "selection", "--data",
                      str(tmp_path / "none.h5"), "--out", str(tmp_path)]) == 2
    assert "no such dataset file" in capsys.readouterr().err
    assert not (tmp_path / "trials.csv").exists()


def test_dava_eval_runs_the_selection_set(tmp_path: Path) -> None:
    """The expert on two selection layouts per motion: the trials stand where the set says."""
    data = collect(CollectConfig(out=tmp_path / "d.h5", seed=1, limit=1, val_per_motion=1,
                                 image_size=32), progress=False)
    out = tmp_path / "eval"
    assert eval_main(["--expert", "--layout-set", "selection", "--data", str(data),
                      "--trials", "2", "--motions", "picking", "--videos", "0", "--quiet",
                      "--out", str(out)]) == 0
    import json

    import pandas as pd

    trials = pd.read_csv(out / "trials.csv")
    want = _positions(selection_layouts(1, 2, ["picking"])["picking"])
    got = _positions([Layout.from_dict(json.loads(v)) for v in trials["layout"]])
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert trials["success"].sum() == 2


def test_dava_eval_tracks_an_eval_time_lever(tmp_path: Path) -> None:
    """--track records the evaluation as a FINISHED MLflow run tagged with its lever and layout
    set, which the lever table reads; --lever without --track is refused before any trial."""
    from dava_core.experiments import report
    from dava_core.experiments import tracking as tr

    data = collect(CollectConfig(out=tmp_path / "d.h5", seed=1, limit=1, val_per_motion=1,
                                 image_size=32), progress=False)
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    common = ["--mean-plan", str(data), "--layout-set", "selection", "--trials", "2",
              "--motions", "picking", "--videos", "0", "--quiet", "--tracking-uri", uri]
    assert eval_main([*common, "--out", str(tmp_path / "a"), "--lever", "x"]) == 2
    assert not (tmp_path / "a").exists()
    assert eval_main([*common, "--out", str(tmp_path / "b"), "--track", "lev",
                      "--lever", "baseline"]) == 0
    client = tr.connect(uri)
    (run,) = client.search_runs([client.get_experiment_by_name("lev").experiment_id])
    assert run.info.status == "FINISHED"
    assert run.data.tags[tr.TAG_LEVER] == "baseline"
    assert run.data.tags[tr.TAG_LAYOUT_SET] == "selection"
    assert run.data.tags[tr.TAG_MODEL] == "mean_plan"
    from dava_sim.dataset import array_checksum  # the plans' dataset, named as a fit names it
    assert run.data.tags[tr.TAG_DATASET_CHECKSUM] == array_checksum(data)
    assert run.data.metrics["success/picking/trials"] == 2
    # the trials are kept with the run, as a training run keeps its own (lever tables read them)
    assert {a.path for a in client.list_artifacts(run.info.run_id, "eval")} == {
        "eval/trials.csv", "eval/metrics.json"}
    frame = report.lever_frame(report.load_runs(client, "lev"))
    assert frame[["lever", "model", "motion", "trials"]].values.tolist() == [
        ["baseline", "mean_plan", "picking", 2]]
    # an experiment of evaluations only: its training table says '-' per seed, not nothing
    training = report.lever_training_frame(report.load_runs(client, "lev"), frame)
    assert training[["val_loss_joint", "fit_min"]].values.tolist() == [["-", "-"]]
