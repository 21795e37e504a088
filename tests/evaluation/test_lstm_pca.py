"""The LSTM-state PCA (Fig. 9): per-cell slices, the PCA itself, and a real recorded drag."""

from __future__ import annotations

import numpy as np
import torch
from dava_core.analysis.lstm_pca import lstm_slices, pca, plot_pca, project_states, record_drags
from dava_core.evaluation.policy import ModelPolicy
from dava_core.models.registry import build_module


def test_pca_finds_the_direction_of_largest_spread() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(500, 3)) * [5.0, 1.0, 0.1]
    mean, comp, ratio = pca(x, 2)
    assert abs(abs(comp[0, 0]) - 1) < 0.01 and abs(abs(comp[1, 1]) - 1) < 0.05
    assert ratio[0] > 0.9 and ratio.sum() <= 1


def test_slices_follow_the_predictor() -> None:
    layered = lstm_slices(build_module("active_layered", joint_dim=8))
    assert {k: v.stop - v.start for k, v in layered.items()} == \
        {"feat": 30, "coord": 30, "joint": 30, "shared": 20}
    single = lstm_slices(build_module("passive_single", joint_dim=8))
    assert list(single) == ["single"]


def test_recorded_drags_project_per_cell(tmp_path) -> None:
    torch.manual_seed(0)
    module = build_module("active_layered", joint_dim=8)
    states = record_drags(ModelPolicy(module), ["squeegee", "rake"], trials=1, seed=3,
                          tmp=tmp_path)
    assert set(states) == {"squeegee", "rake"}
    assert states["rake"].shape[0] == 1 and states["rake"].shape[2] == 2 * 110
    proj = project_states(states, lstm_slices(module))
    assert set(proj) == {"feat", "coord", "joint", "shared"}
    t = states["rake"].shape[1]
    assert proj["feat"]["rake"].shape == (t, 2)
    out = plot_pca(proj, tmp_path / "pca.png", "test")
    assert out.stat().st_size > 0
