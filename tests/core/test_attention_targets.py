"""Where the heads look: per-head target distances and the bottle-position R^2, on synthetic
episodes whose answer is known, and on a real (untrained) model's teacher-forced pass."""

import numpy as np
import pytest
import torch
from dava_core.analysis.attention_targets import (
    TARGETS,
    head_targets,
    position_r2,
    teacher_forced_attention,
)
from dava_core.data.normalize import Normalizer
from dava_core.models.registry import build_module
from dava_sim.dataset import Episode


def _episode(rng: np.random.Generator, t: int = 12, size: int = 16) -> Episode:
    priv = {}
    for name in TARGETS:
        start = rng.uniform(0.1, 0.9, 2)
        drift = np.linspace(0, 1, t)[:, None] * rng.uniform(-0.05, 0.05, 2)
        priv[f"{name}_uv"] = (start + drift).astype(np.float32)
        priv[name] = np.zeros((t, 3), np.float32)
    return Episode(motion="picking", image=rng.integers(0, 255, (t, size, size, 3), np.uint8),
                   joint=rng.uniform(-1, 1, (t, 8)).astype(np.float32),
                   action=rng.uniform(-1, 1, (t, 8)).astype(np.float32),
                   phase=np.zeros(t, np.int8), privileged=priv, layout={}, seed=0)


def test_a_head_that_follows_the_object_is_assigned_to_it() -> None:
    rng = np.random.default_rng(0)
    eps = [_episode(rng) for _ in range(8)]
    coords = []
    for ep in eps:
        t = ep.length
        c = np.empty((t, 3, 2), np.float32)
        c[:, 0] = ep.privileged["object_uv"] + 0.01  # follows the bottle
        c[:, 1] = ep.privileged["tool_blade_uv"]  # follows the blade
        c[:, 2] = (0.0, 0.0)  # the top-left corner, whatever the layout
        coords.append(c)
    ht = head_targets(coords, eps, radius=0.05)
    assert ht.closest() == ["object", "tool_blade", "none"]
    assert ht.on_scene() == 2
    assert ht.share_within[0, TARGETS.index("object")] == 1.0
    r2 = position_r2(coords, eps)
    assert r2.min() > 0.99  # head 0 gives the bottle's position exactly
    fixed = [np.zeros_like(c) for c in coords]
    assert np.abs(position_r2(fixed, eps)).max() < 1e-6  # constant heads carry nothing


def test_bad_inputs_name_the_problem() -> None:
    rng = np.random.default_rng(1)
    eps = [_episode(rng) for _ in range(3)]
    with pytest.raises(ValueError, match="one coordinate array per episode"):
        head_targets([np.zeros((12, 2, 2))], eps)
    del eps[0].privileged["object_uv"]
    with pytest.raises(ValueError, match="re-collect"):
        head_targets([np.zeros((12, 2, 2))] * 3, eps)


def test_teacher_forced_attention_of_a_real_model() -> None:
    rng = np.random.default_rng(2)
    eps = [_episode(rng) for _ in range(2)]
    norm = Normalizer.fit(np.concatenate([e.joint for e in eps]), (0.1, 0.9))
    torch.manual_seed(0)
    module = build_module("active_layered", normalizer=norm.to_dict(), joint_dim=8)
    coords, peak = teacher_forced_attention(module, eps)
    assert [c.shape for c in coords] == [(12, 4, 2)] * 2
    assert all(((c >= 0) & (c <= 1)).all() for c in coords)
    assert peak is not None and peak.shape == (4,)
    assert ((peak > 0) & (peak <= 1)).all()


def test_probe_callback_logs_every_k_epochs(tmp_path, synth_writer) -> None:
    """The probe inside a real fit: attention/* at the epochs due, on the object it can see."""
    from dava_core.analysis.attention_targets import AttentionProbeCallback
    from dava_core.training.train import fit_model

    path = synth_writer(tmp_path, lengths=(6, 6, 6), val_lengths=(6,))
    probe = AttentionProbeCallback(str(path), every_n_epochs=2)
    fit_model("passive_single", {"path": path, "batch_size": 2},
              {"max_epochs": 3, "accelerator": "cpu"}, tmp_path / "run", progress_bar=False,
              callbacks=[probe])
    assert [h["epoch"] for h in probe.history] == [1.0, 2.0]  # epoch 2 and the last
    last = probe.history[-1]
    # the synthetic episodes project only the object: no tool R^2
    assert set(last) == {"epoch", "attention/heads_on_scene", "attention/object_r2",
                         "attention/peak", "precision/tip_cm", "precision/grasp_tip_cm"}
    assert 0 <= last["attention/heads_on_scene"] <= 4
    assert 0 < last["attention/peak"] <= 1
    assert last["attention/object_r2"] == 0.0  # the synthetic object never moves
