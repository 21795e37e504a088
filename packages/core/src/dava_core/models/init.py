"""Keras-like initialisation (the lab's practice, cf. eipl): the paper's settings were tuned
with it, and PyTorch's defaults train these small recurrent models noticeably slower."""

from __future__ import annotations

from torch import nn


def keras_init(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for conv/linear; for LSTM cells Xavier input
    weights, orthogonal recurrent weights, zero biases. Use as ``model.apply(keras_init)``."""
    if isinstance(module, nn.LSTMCell):
        nn.init.xavier_uniform_(module.weight_ih)
        nn.init.orthogonal_(module.weight_hh)
        nn.init.zeros_(module.bias_ih)
        nn.init.zeros_(module.bias_hh)
    elif isinstance(module, nn.Conv2d | nn.ConvTranspose2d | nn.Linear):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
