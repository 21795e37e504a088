"""Query sources for the attention (paper Section III-D and the Passive ablation).

Active: Q^t = MLP(h^{t-1}) with h the previous shared (or single) LSTM hidden state; at t = 0
h is the zero vector (the predictor's initial state), so Q^0 = MLP(0) = the last layer's bias.
That bias is drawn N(0, bias_std^2) (default 1, as Passive's query): with the zero bias of a
Keras-like init every head's query is exactly 0 at t = 0 and 1 and ~0.01 after, all heatmaps
are uniform and the heads, identical, stay identical.
Passive: one learned query per head, independent of the model's state.

``norm`` (either source): each head's query is rescaled to that L2 norm, so only its direction
is learned. Why: unbounded, the Active MLP's output grows to norms of 50-170 under lr 3e-3
(trained Active+Layered; Passive queries stay at 3-4.5), the logits reach ranges of 1000-12000
and every heatmap is one-hot on a fixed cell with no gradient left. The keys stay free, so a
head can still be as sharp as the image calls for.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def _rescale(q: Tensor, norm: float | None) -> Tensor:
    """``(..., q_dim)`` -> the same directions at L2 norm ``norm`` (unchanged when None)."""
    return q if norm is None else F.normalize(q, dim=-1) * norm


class ActiveQuery(nn.Module):
    """MLP ``{300, 100, 60, q_dim*N}``: ``(B, state_dim)`` -> ``(B, N, q_dim)``."""

    depends_on_state = True

    def __init__(self, state_dim: int, heads: int, q_dim: int,
                 hidden: Sequence[int] = (300, 100, 60), bias_std: float = 1.0,
                 norm: float | None = None) -> None:
        super().__init__()
        self.norm = norm
        dims = [state_dim, *hidden]
        layers: list[nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            layers += [nn.Linear(a, b), nn.LeakyReLU(0.3)]
        layers.append(nn.Linear(dims[-1], heads * q_dim))  # linear: Q may take either sign
        self.net = nn.Sequential(*layers)
        self.heads, self.q_dim = heads, q_dim
        self.bias_std = float(bias_std)
        self.reset_query_bias()

    def reset_query_bias(self) -> None:
        """Draw the last layer's bias (= Q^0, distinct per head); call after a global init."""
        last = self.net[-1]
        assert isinstance(last, nn.Linear) and last.bias is not None
        with torch.no_grad():
            last.bias.normal_(0.0, self.bias_std)

    def forward(self, h: Tensor) -> Tensor:
        return _rescale(self.net(h).reshape(h.shape[0], self.heads, self.q_dim), self.norm)


class PassiveQuery(nn.Module):
    """A learned ``(N, q_dim)`` query, broadcast over the batch; ignores ``h``."""

    depends_on_state = False

    def __init__(self, state_dim: int, heads: int, q_dim: int, bias_std: float = 1.0,
                 norm: float | None = None, **_: object) -> None:
        super().__init__()
        self.norm = norm
        # N(0, bias_std^2): distinct heads from the start, else identical heads stay identical.
        self.query = nn.Parameter(torch.randn(heads, q_dim) * bias_std)

    def reset_query_bias(self) -> None:
        """Nothing to redo: the query is its own parameter, untouched by the global init."""

    def forward(self, h: Tensor) -> Tensor:
        return _rescale(self.query, self.norm).unsqueeze(0).expand(h.shape[0], -1, -1)
