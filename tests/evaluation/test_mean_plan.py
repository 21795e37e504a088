"""The blind reference (dava-eval --mean-plan): each motion's mean training command sequence,
replayed open loop. It must be the mean of the dataset's commands, replay one demonstration
exactly when the dataset holds one, and refuse what it cannot evaluate before any trial."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dava_core.evaluation.mean_plan import MeanPlanPolicy, mean_plans
from dava_core.evaluation.rollout import evaluate
from dava_core.experiments.evaluate_cli import main
from dava_sim.collect import CollectConfig, collect
from dava_sim.dataset import read_dataset
from dava_sim.layouts import Layout


@pytest.fixture(scope="module")
def one_pick(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("meanplan") / "d.h5"
    return collect(CollectConfig(out=out, limit=1, motions=("picking",), val_per_motion=0,
                                 image_size=32), progress=False)


def test_plans_are_the_per_step_mean_of_the_commands() -> None:
    a = np.zeros((4, 8), np.float32)
    b = np.ones((3, 8), np.float32)  # shorter: holds its last command
    policy = MeanPlanPolicy({"picking": np.mean([a, np.concatenate([b, b[-1:]])], 0)})
    policy.bind([], "picking")
    policy.reset(2)
    out = [policy.step(np.zeros((2, 8, 8, 3), np.uint8), np.zeros((2, 8), np.float32))[0]
           for _ in range(6)]
    assert all(o.shape == (2, 8) for o in out)
    np.testing.assert_allclose(out[0], 0.5)
    np.testing.assert_allclose(out[5], 0.5)  # past the end: the last command held
    with pytest.raises(ValueError, match="no training episodes of dragging"):
        policy.bind([], "dragging")


def test_one_demonstration_replays_exactly_and_succeeds(one_pick: Path) -> None:
    ep = read_dataset(one_pick).splits["train"][0]
    plans = mean_plans(one_pick)
    np.testing.assert_array_equal(plans["picking"], ep.action)
    layout = Layout.from_dict(ep.layout)
    res = evaluate(MeanPlanPolicy(plans), [layout], "picking", horizon=ep.length - 1,
                   batch_size=1, progress=False)
    assert res.records[0].success  # the plan of that layout, at that layout


def test_cli_refuses_a_missing_dataset_or_motion_before_any_trial(one_pick, tmp_path,
                                                                  capsys) -> None:
    assert main(["--mean-plan", str(tmp_path / "none.h5"), "--out", str(tmp_path / "a")]) == 2
    assert "none.h5" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    assert main(["--mean-plan", str(one_pick), "--motions", "picking", "dragging",
                 "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "no training episodes of ['dragging']" in err and "--motions picking" in err
    assert not (tmp_path / "b").exists()
