"""The onset probe (dava_core.analysis.motion_choice): 1 for a model whose first commands follow
the image, <= 0 for one that starts the same way everywhere or reads the motion from the
teacher-forced joints; and on a real model's forward."""

import numpy as np
import pytest
import torch
from dava_core.analysis.motion_choice import onset_displacements, onset_r2
from dava_core.data.normalize import Normalizer
from dava_core.models.registry import build_module
from dava_sim.dataset import Episode


def _episode(rng: np.random.Generator, motion: str, speed: float, row: int, t: int = 10
             ) -> Episode:
    """The motion's start is drawn in the image (a bright row) and in the commands."""
    image = np.zeros((t, 16, 16, 3), np.uint8)
    image[:, row, :, :] = 255  # a per-episode mark the oracle can read
    ramp = np.linspace(0, 1, t)[:, None]
    action = (ramp * speed * rng.uniform(0.5, 1.5, 8)).astype(np.float32)
    joint = np.vstack([action[:1], action[:-1]])  # observed = the previous command
    return Episode(motion=motion, image=image, joint=joint, action=action,
                   phase=np.zeros(t, np.int8), privileged={}, layout={}, seed=0)


class _Fake(torch.nn.Module):
    """A module with a ``normalizer`` and a ``model(images, joints) -> {"joint"}``."""

    def __init__(self, norm: Normalizer, fn) -> None:
        super().__init__()
        self.normalizer, self.fn = norm, fn
        self.w = torch.nn.Parameter(torch.zeros(1))

    def model(self, images: torch.Tensor, joints: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"joint": self.fn(images, joints)}


@pytest.fixture
def episodes() -> list[Episode]:
    rng = np.random.default_rng(0)
    return [_episode(rng, m, s, row) for row, (m, s)
            in enumerate([("picking", 0.1), ("dragging", 0.8)] * 4)]


def test_a_model_that_reads_the_image_scores_one_and_others_do_not(episodes) -> None:
    norm = Normalizer.fit(np.concatenate([e.action for e in episodes]), (0.1, 0.9))
    by_image = {e.image[0].tobytes(): norm.normalize_joint_np(e.action) for e in episodes}

    def oracle(images, joints):  # looks the episode up by its first frame
        key = (images[0, 0].permute(1, 2, 0) * 255).round().to(torch.uint8).numpy().tobytes()
        return torch.from_numpy(by_image[key][: images.shape[1]])[None]

    assert onset_r2(_Fake(norm, oracle), episodes) == pytest.approx(1.0, abs=1e-5)
    # the same start whatever the image
    const = _Fake(norm, lambda im, j: torch.zeros(1, im.shape[1], 8))
    assert onset_r2(const, episodes) <= 0.0
    # echoing the input joints: teacher-forced they reveal the motion, held they do not
    echo = _Fake(norm, lambda im, j: j)
    assert onset_r2(echo, episodes) <= 0.0


def test_demonstrated_displacement_is_the_normalised_command_change(episodes) -> None:
    norm = Normalizer.fit(np.concatenate([e.action for e in episodes]), (0.1, 0.9))
    const = _Fake(norm, lambda im, j: torch.zeros(1, im.shape[1], 8))
    pred, demo = onset_displacements(const, episodes, steps=4)
    assert pred.shape == demo.shape == (8, 7)
    a = norm.normalize_joint_np(episodes[1].action)
    assert np.allclose(demo[1], a[3, :7] - a[0, :7])


def test_bad_inputs_name_the_problem(episodes) -> None:
    norm = Normalizer.fit(np.concatenate([e.action for e in episodes]), (0.1, 0.9))
    const = _Fake(norm, lambda im, j: torch.zeros(1, im.shape[1], 8))
    with pytest.raises(ValueError, match="at least 2 episodes"):
        onset_r2(const, episodes[:1])
    with pytest.raises(ValueError, match="steps must be"):
        onset_displacements(const, episodes, steps=1)
    same = [episodes[0]] * 3
    with pytest.raises(ValueError, match="different motions"):
        onset_r2(const, same)


def test_runs_on_a_real_model(episodes) -> None:
    norm = Normalizer.fit(np.concatenate([e.action for e in episodes]), (0.1, 0.9))
    torch.manual_seed(0)
    module = build_module("active_layered", normalizer=norm.to_dict(), joint_dim=8)
    r2 = onset_r2(module, episodes)
    assert np.isfinite(r2) and r2 <= 1.0


def test_probe_callback_logs_the_onset_for_a_model_without_attention(tmp_path,
                                                                     make_dataset) -> None:
    """Vanilla FCN has no heads: the callback still logs choice/onset_r2 in a real fit."""
    import dava_baselines  # noqa: F401  (registers the baselines)
    from dava_core.analysis.attention_targets import AttentionProbeCallback
    from dava_core.training.train import fit_model

    path = make_dataset(lengths=(8, 8, 8, 8), val_lengths=(8,),
                        motions=("picking", "dragging"))
    probe = AttentionProbeCallback(str(path), every_n_epochs=1)
    fit_model("vanilla_fcn", {"path": path, "batch_size": 2},
              {"max_epochs": 2, "accelerator": "cpu"}, tmp_path / "run", progress_bar=False,
              callbacks=[probe])
    assert [h["epoch"] for h in probe.history] == [0.0, 1.0]
    # and the precision probe, which needs no attention either
    assert set(probe.history[-1]) == {"epoch", "choice/onset_r2", "precision/tip_cm",
                                      "precision/grasp_tip_cm"}
    assert np.isfinite(probe.history[-1]["choice/onset_r2"])
