"""The baselines' motion predictor: ONE LSTM over the concatenated modalities.

Wraps ``nn.LSTM`` so teacher forcing runs the whole sequence in one call (a fused loop in C++ /
cuDNN) while the closed loop runs the *same* weights one step at a time; both paths compute the
same function (tested). State ``(h, c)``, each ``(B, hidden)``; zeros is the initial state.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

State = tuple[Tensor, Tensor]  # (h, c), each (B, hidden)


class SequenceLSTM(nn.Module):
    """``x (B, T, input_dim)`` -> hidden states ``(B, T, hidden)``; or one step ``(B, input_dim)``.

    Keras-like initialisation (eipl, dava_core.models.init): Xavier-uniform input weights,
    orthogonal recurrent weights, zero biases.
    """

    def __init__(self, input_dim: int, hidden: int) -> None:
        super().__init__()
        self.input_dim, self.hidden = int(input_dim), int(hidden)
        self.lstm = nn.LSTM(self.input_dim, self.hidden, batch_first=True)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for name, p in self.lstm.named_parameters():
            if name.startswith("weight_ih"):
                nn.init.xavier_uniform_(p)
            elif name.startswith("weight_hh"):
                nn.init.orthogonal_(p)
            else:
                nn.init.zeros_(p)

    def init_state(self, batch: int) -> State:
        ref = next(self.lstm.parameters())
        z = torch.zeros(batch, self.hidden, device=ref.device, dtype=ref.dtype)
        return z, z.clone()

    def forward(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        """Whole sequence: ``x (B, T, input_dim)`` -> ``(h_seq (B, T, hidden), last state)``."""
        h0, c0 = state
        out, (h, c) = self.lstm(x, (h0.unsqueeze(0).contiguous(), c0.unsqueeze(0).contiguous()))
        return out, (h.squeeze(0), c.squeeze(0))

    def step(self, x: Tensor, state: State) -> tuple[Tensor, State]:
        """One step: ``x (B, input_dim)`` -> ``(h (B, hidden), state)``."""
        out, state = self(x.unsqueeze(1), state)
        return out.squeeze(1), state
