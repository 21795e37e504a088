"""The grasp-precision probe (dava_core.analysis.grasp_precision): the arm's forward kinematics
agree with the simulator, a perfect model of the commands scores 0 cm, and a model whose
command is off puts the tip exactly as far off as the kinematics say."""

from pathlib import Path

import numpy as np
import pytest
import torch
from dava_core.analysis.grasp_precision import (
    GRASP_TIP_METRIC,
    TIP_METRIC,
    grasp_steps,
    precision_metrics,
    tip_positions,
)
from dava_core.data.normalize import Normalizer
from dava_sim.collect import CollectConfig, collect
from dava_sim.dataset import read_dataset


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> list:
    out = tmp_path_factory.mktemp("precision") / "d.h5"
    path = collect(CollectConfig(out=out, limit=1, val_per_motion=0, image_size=32),
                   progress=False)
    return read_dataset(path).splits["train"]


class _Echo(torch.nn.Module):
    """Predicts the episode's own normalised commands, plus ``offset`` [rad] on one joint."""

    def __init__(self, norm: Normalizer, episode, joint: int = 0, offset: float = 0.0) -> None:
        super().__init__()
        self.normalizer = norm
        cmd = episode.action.copy()
        cmd[:, joint] += offset
        self.cmd = torch.from_numpy(norm.normalize_joint_np(cmd).astype(np.float32))
        self.w = torch.nn.Parameter(torch.zeros(1))

    def model(self, images: torch.Tensor, joints: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"joint": self.cmd[None, : images.shape[1]]}


def test_forward_kinematics_match_the_simulated_gripper_tip(episodes) -> None:
    for ep in episodes:
        # the observed joints are the simulator's state, so FK must land on its tip site
        err = np.linalg.norm(tip_positions(ep.joint) - ep.privileged["gripper_tip"], axis=-1)
        assert err.max() < 2e-3, (ep.motion, err.max())


def test_every_demonstration_has_its_grasps_found(episodes) -> None:
    counts = {ep.motion: len(grasp_steps(ep.action)) for ep in episodes}
    # picking closes on the bottle; dragging on the tool; consecutive on the tool, then bottle
    assert counts == {"picking": 1, "dragging": 1, "consecutive": 2}


def test_a_perfect_model_scores_zero_and_an_offset_one_scores_its_distance(episodes) -> None:
    ep = next(e for e in episodes if e.motion == "picking")
    norm = Normalizer.fit(np.concatenate([ep.joint, ep.action]), (0.1, 0.9))
    perfect = precision_metrics(_Echo(norm, ep), [ep])
    assert perfect[TIP_METRIC] < 1e-3 and perfect[GRASP_TIP_METRIC] < 1e-3
    # base yaw off by 0.05 rad: the tip swings about the vertical base axis
    off = precision_metrics(_Echo(norm, ep, joint=0, offset=0.05), [ep])
    g = grasp_steps(ep.action)[0]
    radius = np.linalg.norm(tip_positions(ep.action[g:g + 1])[0, :2])
    assert off[GRASP_TIP_METRIC] == pytest.approx(100 * 2 * radius * np.sin(0.025), rel=0.02)
    assert off[TIP_METRIC] > 1.0


def test_no_episode_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="at least one episode"):
        precision_metrics(torch.nn.Linear(1, 1), [])


def test_probe_callback_logs_precision_on_the_validation_episodes(tmp_path: Path,
                                                                   episodes) -> None:
    from dava_core.analysis.attention_targets import AttentionProbeCallback
    from dava_core.training.train import fit_model

    path = collect(CollectConfig(out=tmp_path / "d.h5", limit=1, val_per_motion=1,
                                 image_size=32, motions=("picking",)), progress=False)
    probe = AttentionProbeCallback(str(path), every_n_epochs=1)
    assert [ep.name for ep in probe.precision_episodes] == \
        [ep.name for ep in read_dataset(path).splits["val"]]
    fit_model("active_layered", {"path": path, "batch_size": 1},
              {"max_epochs": 1, "accelerator": "cpu"}, tmp_path / "run", progress_bar=False,
              callbacks=[probe])
    last = probe.history[-1]
    assert last[TIP_METRIC] > 0 and last[GRASP_TIP_METRIC] > 0
