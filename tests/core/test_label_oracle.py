"""The label oracle: a perfect model of the training labels must succeed in the simulator.

These tests would have caught the all-zero Table I before a 50-minute run: the first labels
(the next observed joints) cannot be executed by the position servos, the commands can.
"""

from pathlib import Path

import numpy as np
import pytest
from dava_core.data.datamodule import DemoDataModule
from dava_core.evaluation.label_oracle import ReplayPolicy, replay_labels
from dava_sim.collect import CollectConfig, collect


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("oracle") / "d.h5"
    # 2 training episodes per motion at the collection's jittered training layouts
    return collect(CollectConfig(out=out, limit=2, val_per_motion=0, image_size=32),
                   progress=False)


def test_replayed_targets_succeed_on_every_episode(small_dataset: Path) -> None:
    result = replay_labels(small_dataset, "target")
    counts = result.counts()
    assert set(counts) == {"picking", "dragging", "consecutive"}
    for motion, (k, n) in counts.items():
        assert n == 2 and k == n, f"{motion}: replayed commands succeed {k}/{n}"


def test_replayed_observed_joints_fail_to_pick(small_dataset: Path) -> None:
    """Why the labels are actions: holding the bottle the observed opening is its width
    (~6.6 cm) while the command is 0, so replaying observations never squeezes it."""
    k, n = replay_labels(small_dataset, "joint").counts()["picking"]
    assert k == 0, f"observed joints replayed as commands picked {k}/{n}"
    dm = DemoDataModule(small_dataset)
    dm.setup()
    ep = dm._require().splits["train"][0]
    assert ep.motion == "picking"
    holding = ep.action[:, 7] < 1e-3  # gripper commanded closed
    assert holding.any()
    assert float(np.max(ep.joint[holding, 7] - ep.action[holding, 7])) > 0.05


def test_targets_are_the_normalised_commands(small_dataset: Path) -> None:
    dm = DemoDataModule(small_dataset, batch_size=6, shuffle=False)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    assert batch["target"].shape == batch["joint"].shape
    eps = dm._require().splits["train"]
    raw = dm.normalizer.denormalize_joint_np(batch["target"][0, : eps[0].length].numpy())
    np.testing.assert_allclose(raw, eps[0].action, atol=1e-5)
    # one scaling covers both: commands and observations stay inside the training range
    for key in ("target", "joint"):
        v = batch[key][batch["mask"]]
        assert float(v.min()) >= 0.1 - 1e-5 and float(v.max()) <= 0.9 + 1e-5


def test_replay_policy_refuses_a_batch_of_another_size() -> None:
    policy = ReplayPolicy([np.zeros((3, 8)), np.zeros((3, 8))])
    with pytest.raises(ValueError, match="one batch"):
        policy.reset(3)
    with pytest.raises(ValueError, match=r"\(T, 8\)"):
        ReplayPolicy([np.zeros((3, 7))])
