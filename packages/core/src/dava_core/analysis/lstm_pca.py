"""The paper's Fig. 9: principal components of each LSTM's state while dragging with the trained
tool and with untrained ones.

``dava-pca`` drags closed loop with each tool (seeded test layouts, the tool given to
``sample_test_layouts``), records every LSTM's hidden state per step (the policy's
``state/lstm``: h then c of all cells, ``dava_core.models.predictor``), fits one PCA per LSTM over
all tools' steps (hidden state h only) and draws one panel per LSTM (shared, feature, coordinate,
joint for the layered predictor; the one LSTM for a single one) with the first two components:
a line per tool (the mean over its trials at each step), the initial state marked. The paper
reads: the shared, coordinate and joint LSTMs move alike for every tool, the feature LSTM
diverges after the grasp.

The command line is ``dava-pca`` (:mod:`dava_core.experiments.pca_cli`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

PANEL_ORDER = ("shared", "feat", "coord", "joint", "single")
PANEL_TITLES = {"shared": "shared LSTM", "feat": "feature LSTM", "coord": "coordinate LSTM",
                "joint": "joint LSTM", "single": "LSTM (single predictor)"}


def lstm_slices(module: object) -> dict[str, slice]:
    """``{cell name: slice of the hidden state h}`` of a trained family model's predictor."""
    bank = getattr(getattr(getattr(module, "model", None), "predictor", None), "bank", None)
    if bank is None:
        raise ValueError("the model has no LSTM predictor bank (not an attention-family model)")
    return {name: slice(bank.offset[name], bank.offset[name] + spec.hidden)
            for name, spec in bank.specs.items()}


def pca(x: np.ndarray, k: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``x (n, d)`` -> (mean (d,), components (k, d), explained variance ratio (k,))."""
    mean = x.mean(0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    var = s ** 2
    ratio = var / var.sum() if var.sum() > 0 else np.zeros_like(var)
    return mean, vt[:k], ratio[:k]


def project_states(states: Mapping[str, np.ndarray], slices: Mapping[str, slice], k: int = 2
                   ) -> dict[str, dict[str, np.ndarray | float]]:
    """states[tool] ``(trials, T, 2U)`` (h then c) -> per cell: per tool the mean trajectory
    ``(T, k)`` in that cell's principal components (fitted over all tools' steps), and the
    explained variance ratios under ``"_ratio"``."""
    out: dict[str, dict[str, np.ndarray | float]] = {}
    for cell, sl in slices.items():
        h = {tool: s[..., sl] for tool, s in states.items()}
        mean, comp, ratio = pca(np.concatenate([v.reshape(-1, v.shape[-1]) for v in h.values()]),
                                k)
        out[cell] = {tool: ((v - mean) @ comp.T).mean(0) for tool, v in h.items()}
        out[cell]["_ratio"] = ratio
    return out


def plot_pca(proj: Mapping[str, Mapping[str, np.ndarray]], path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = [c for c in PANEL_ORDER if c in proj]
    fig, axes = plt.subplots(1, len(cells), figsize=(4.2 * len(cells), 4), squeeze=False)
    for ax, cell in zip(axes[0], cells, strict=True):
        ratio = proj[cell]["_ratio"]
        for i, (tool, traj) in enumerate((t, v) for t, v in proj[cell].items() if t != "_ratio"):
            ax.plot(traj[:, 0], traj[:, 1], "-", color=f"C{i}", lw=1.4, label=tool)
            ax.plot(traj[0, 0], traj[0, 1], "o", color=f"C{i}", ms=6)  # the initial state
        ax.set_title(PANEL_TITLES.get(cell, cell), fontsize=10)
        ax.set_xlabel(f"PC1 ({ratio[0]:.0%})")
        ax.set_ylabel(f"PC2 ({ratio[1]:.0%})" if len(ratio) > 1 else "PC2")
    axes[0][0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def record_drags(policy: object, tools: Sequence[str], trials: int, seed: int, tmp: Path
                 ) -> dict[str, np.ndarray]:
    """Closed-loop drags with each tool; ``{tool: state/lstm (trials, T, 2U)}``."""
    from dava_sim.layouts import sample_test_layouts, tool_spec_check

    from dava_core.evaluation.rollout import default_horizon, evaluate

    out = {}
    for tool in tools:
        tool_spec_check(tool)
        layouts = sample_test_layouts("dragging", trials, seed, tool=tool)
        path = tmp / f"states_{tool}.npz"
        evaluate(policy, layouts, "dragging", horizon=default_horizon("dragging"),
                 batch_size=trials, record_states=path, progress=False)
        rec = np.load(path)
        if "state/lstm" not in rec.files:
            raise ValueError("the policy records no LSTM states (state/lstm)")
        out[tool] = rec["state/lstm"]
    return out
