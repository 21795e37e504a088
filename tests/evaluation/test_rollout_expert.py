"""The scripted expert through the batched evaluator: the reference column of Table I."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from dava_core.evaluation.expert_policy import ExpertPolicy
from dava_core.evaluation.results import EvalResult
from dava_core.evaluation.rollout import evaluate, protocol_layouts, run_protocol
from dava_sim.env import ToolUseEnv
from dava_sim.expert import EPISODE_LENGTH, run_episode
from dava_sim.layouts import MOTIONS

SEED = 1000  # eval.seed of the Hydra config: the layouts the table's expert column uses


@pytest.fixture(scope="module")
def expert_result(tmp_path_factory) -> tuple[EvalResult, object]:
    out = tmp_path_factory.mktemp("expert")
    return run_protocol(ExpertPolicy(), SEED, n_trials=30, out_dir=out, videos_per_motion=0,
                        progress=False), out


@pytest.mark.slow
def test_expert_succeeds_29_of_30_per_motion(expert_result) -> None:
    result, _ = expert_result
    counts = result.counts()
    assert set(counts) == set(MOTIONS)
    for motion, (k, n) in counts.items():
        assert n == 30, motion
        assert k >= 29, (motion, k, [(r.layout_index, r.failure_reason) for r in result.records
                                     if r.motion == motion and not r.success])
    assert result.horizons == {"picking": 72, "dragging": 72, "consecutive": 144}
    for r in result.records:
        assert r.mujoco_warnings == {}, (r.motion, r.layout_index, r.mujoco_warnings)


def test_metrics_and_csv_follow_the_tracking_names(expert_result) -> None:
    from dava_core.experiments.tracking import success_metrics

    result, out = expert_result
    assert result.metrics() == success_metrics(result.counts())
    assert json.loads((out / "metrics.json").read_text()) == result.metrics()
    df = pd.read_csv(out / "trials.csv")
    assert len(df) == 90 and list(df.motion.unique()) == list(MOTIONS)
    assert df.success.sum() == sum(k for k, _ in result.counts().values())
    ok = df[df.success]
    assert ok.failure_reason.isna().all() and ok.first_success_step.notna().all()
    assert df[~df.success].failure_reason.notna().all()


@pytest.mark.parametrize("motion", MOTIONS)
def test_evaluator_reproduces_the_sims_expert_episode(motion: str) -> None:
    """Same layouts, demonstration length: verdict and final object position as run_episode."""
    layouts = protocol_layouts(SEED, 2, [motion])[motion]
    steps = EPISODE_LENGTH[motion] - 1  # run_episode: T frames = T - 1 control steps
    res = evaluate(ExpertPolicy(), layouts, motion, horizon=steps, batch_size=2, progress=False)
    env = ToolUseEnv(layouts[0], render=False)
    try:
        for lay, rec in zip(layouts, res.records, strict=True):
            ep = run_episode(env, motion, layout=lay)
            assert rec.success == ep["success"]
            np.testing.assert_array_equal(np.float32(rec.object_pos), ep["object"][-1])
    finally:
        env.close()


def test_cli_evaluates_a_layout_file_by_path(tmp_path) -> None:
    from dava_core.experiments.evaluate_cli import main
    from dava_sim.layouts import save_layouts

    held_out = tmp_path / "held_out.json"
    save_layouts(held_out, protocol_layouts(7, 2, ["picking"])["picking"])
    out = tmp_path / "eval"
    assert main(["--expert", "--layouts", f"picking={held_out}", "--motions", "picking",
                 "--videos", "0", "--out", str(out), "--quiet"]) == 0
    df = pd.read_csv(out / "trials.csv")
    assert len(df) == 2 and df.success.all()
    assert json.loads(df.layout[1])["object_x"] == json.loads(held_out.read_text())[
        "layouts"][1]["object_x"]


def test_replanning_expert_drags_again_after_a_relocation() -> None:
    """The generalisation tests' relocation condition (the bottle put back at a distant place
    right after the drag): the Table I expert plans one drag and fails every trial; the
    re-planning expert takes the tool again and drags again, and succeeds. On the plain drag it
    is the Table I expert step for step (nothing to re-plan)."""
    from dava_core.evaluation.rollout import default_horizon
    from dava_core.experiments.generalisation import CONDITIONS, DEFAULT_SEED, condition_layouts

    layouts = condition_layouts(CONDITIONS["relocation"], 6, DEFAULT_SEED)
    horizon = default_horizon("consecutive")
    once = evaluate(ExpertPolicy(), layouts, "dragging", horizon=horizon, batch_size=6,
                    progress=False)
    again = evaluate(ExpertPolicy(replan=True), layouts, "dragging", horizon=horizon,
                     batch_size=6, progress=False)
    assert once.counts()["dragging"] == (0, 6)
    assert all(r.events == [{"step": 62, "applied": True}] for r in again.records)
    assert again.counts()["dragging"] == (6, 6), [r.failure_reason for r in again.records]
    plain = protocol_layouts(SEED, 3, ["dragging"])["dragging"]
    a = evaluate(ExpertPolicy(), plain, "dragging", batch_size=3, progress=False)
    b = evaluate(ExpertPolicy(replan=True), plain, "dragging", batch_size=3, progress=False)
    assert [r.object_pos for r in a.records] == [r.object_pos for r in b.records]
