"""dava-dagger: a trained policy drives the arm in real MuJoCo; the labels stay the plan."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
from dava_core.evaluation.policy import load_policy
from dava_core.training.dagger import DEFAULT_OUT, LOOKAHEAD, PolicyDriven, main
from dava_sim.collect import CollectConfig, collect
from dava_sim.dataset import read_dataset
from dava_sim.env import ToolUseEnv
from dava_sim.expert import PHASES, PRECISE_PHASES, run_episode
from dava_sim.layouts import training_layouts


def test_policy_drives_the_arm_off_the_plan_only_away_from_precise_phases(
        tiny_checkpoint: Path) -> None:
    layout = training_layouts("picking")[0]
    env = ToolUseEnv(layout, image_size=(32, 32))
    try:
        clean = run_episode(env, "picking", rng=np.random.default_rng(0), layout=layout)
        drive = PolicyDriven(load_policy(tiny_checkpoint, joint_dim=8), share=1.0)
        driven = run_episode(env, "picking", rng=np.random.default_rng(0), layout=layout,
                             noise=drive)
    finally:
        env.close()
    # the pick is planned at frame 0 from the same scene: the labels are the clean plan
    np.testing.assert_array_equal(driven["action"], clean["action"])
    dev = np.array(drive.deviation)  # dev[t]: the command applied after frame t
    assert dev.shape == (59,)
    precise = np.array([PHASES[p] in PRECISE_PHASES for p in clean["phase"]])
    to_plan = precise[1:].copy()
    to_plan[-1] = True  # the last command is the plan's too
    assert np.all(dev[to_plan] == 0.0), "the policy must not act during a precise phase"
    first = int(np.argmax(precise))  # the grasp's first frame
    gates = np.array(drive.gates)
    # from the neutral start the drive rises by GATE_RATE per frame, is full until LOOKAHEAD
    # frames before the grasp, then hands over linearly
    np.testing.assert_allclose(gates[:4], [0.25, 0.5, 0.75, 1.0])
    assert np.all(gates[4:first - LOOKAHEAD] == 1.0)
    np.testing.assert_allclose(gates[first - LOOKAHEAD:first],
                               np.arange(LOOKAHEAD - 1, -1, -1) / LOOKAHEAD)
    assert np.all(np.diff(gates) <= 0.25 + 1e-12), "after a precise phase the drive rises slowly"
    assert dev[:first - LOOKAHEAD].max() > 0.01, "the untrained policy should leave the plan"
    assert np.abs(driven["joint"] - clean["joint"]).max() > 0.01, "the arm was not driven"
    with pytest.raises(ValueError, match="share"):
        PolicyDriven(load_policy(tiny_checkpoint), share=0.0)


def test_cli_adds_policy_driven_episodes_after_unchanged_clean_ones(tiny_checkpoint: Path,
                                                                   tmp_path: Path) -> None:
    small = dict(image_size=32, motions=("picking",), limit=1, val_per_motion=1)
    clean = collect(CollectConfig(out=tmp_path / "clean.h5", **small), progress=False)
    out = tmp_path / "dagger.h5"
    rc = main(["--checkpoint", str(tiny_checkpoint), "--out", str(out), "--image-size", "32",
               "--motions", "picking", "--limit", "1", "--val-per-motion", "1",
               "--policy-demos-per-layout", "1", "--quiet"])
    assert rc == 0
    a, b = read_dataset(clean), read_dataset(out)
    assert [len(b.splits[s]) for s in ("train", "val")] == [2, 1]
    for split in ("train", "val"):
        for ea, eb in zip(a.splits[split], b.splits[split], strict=False):
            np.testing.assert_array_equal(ea.image, eb.image)
            np.testing.assert_array_equal(ea.action, eb.action)
    extra = b.splits["train"][1]
    assert extra.success and extra.motion == "picking"
    with h5py.File(out) as f:
        cfg = json.loads(f.attrs["config"])
    assert cfg["policy_demos_per_layout"] == 1
    assert cfg["policy_source"].startswith("last.ckpt sha256:")


def test_bad_inputs_name_the_fix_and_write_nothing(tiny_checkpoint: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.h5"
    missing = tmp_path / "nope.ckpt"
    assert main(["--checkpoint", str(missing), "--out", str(out), "--quiet"]) == 2
    assert str(missing) in capsys.readouterr().err and not out.exists()
    # the tiny model sees 32x32 images; the collection's default is 64
    assert main(["--checkpoint", str(tiny_checkpoint), "--out", str(out), "--quiet"]) == 2
    assert "--image-size 32" in capsys.readouterr().err and not out.exists()
    assert main(["--checkpoint", str(tiny_checkpoint), "--out", str(out), "--image-size", "32",
                 "--policy-share", "0", "--quiet"]) == 2
    assert "policy_share=0.0" in capsys.readouterr().err and not out.exists()
    with pytest.raises(ValueError, match="dava-dagger"):
        collect(CollectConfig(out=out, policy_demos_per_layout=1, policy_source="x"),
                progress=False)
    with pytest.raises(ValueError, match="dava-dagger --checkpoint"):
        CollectConfig(out=out, policy_demos_per_layout=1).validate()
    assert not out.exists()
    assert DEFAULT_OUT != CollectConfig().out, "dava-dagger must not overwrite dava-collect's file"
