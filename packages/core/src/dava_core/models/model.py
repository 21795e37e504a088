"""The Active/Passive x Layered/Single visuomotor attention family as ONE configurable module.

An ablation is a :class:`ModelConfig`, not a class: ``VARIANTS`` holds the paper's four.

Two entry points computing the same function (a test proves it):

* :meth:`VisuomotorAttentionModel.forward` - teacher-forced over whole sequences. FCN1/FCN2 run
  over all B*T frames in one call (the convolutions are the bulk of the FLOPs); only query,
  attention and LSTM steps loop over time. With a Passive query even the attention runs once
  over all steps, since the query does not depend on the state.
* :meth:`VisuomotorAttentionModel.step` - one closed-loop step from ``init_state``.

Both return (per step, or stacked over T at dim 1) a dict::

    joint       (B, J)        the joint command to apply after this frame (normalised units)
    joint_chunk (B, k, J)     with model.action_chunk = k > 1: the commands of this and the
                              next k-1 steps (dava_core.models.chunking)
    feat_pred   (B, N, v)     predicted next A_feat^{t+1}
    coord_pred  (B, N, 2)     predicted next A_coord^{t+1}
    feat        (B, N, v)     A_feat^t from this image
    coords      (B, N, 2)     A_coord^t in [0, 1], x = column, y = row
    heatmaps    (B, N, h, w)  M^t, each head sums to 1
    query       (B, N, q)     Q^t
    state       (B, S)        all LSTM h and c after the step (for the neutral-state loss)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from dava_core.models.attention import SpatialAttention
from dava_core.models.chunking import CommandReadout
from dava_core.models.encoder import FCN, per_distinct_frame
from dava_core.models.frame import FrameCentering
from dava_core.models.init import keras_init
from dava_core.models.plain_config import check_signs
from dava_core.models.predictor import LayeredPredictor, SinglePredictor, State
from dava_core.models.query import ActiveQuery, PassiveQuery

VALUE_ACTIVATIONS = ("linear", "tanh")


@dataclass(frozen=True)
class ModelConfig(CommandReadout):
    """Architecture; defaults are the paper's (Section IV-C) where it gives them."""

    config_label = "model config"

    query: Literal["active", "passive"] = "active"
    predictor: Literal["layered", "single"] = "layered"
    heads: int = 4  # N
    q_dim: int = 10  # = k_dim
    v_dim: int = 10
    fcn_hidden: tuple[int, ...] = (30, 30)  # FCN filters before the last layer
    kernel: int = 3
    stride: int = 2
    # One stride per FCN layer (len(fcn_hidden) + 1 of them); empty: ``stride`` at every layer.
    # 32x32 frames at (2, 2, 1) give the 8x8 maps that 64x64 frames give at stride 2.
    strides: tuple[int, ...] = ()
    query_hidden: tuple[int, ...] = (300, 100, 60)  # Active MLP, then q_dim * N
    modal_hidden: int = 30
    shared_hidden: int = 20
    shared_input: Literal["previous", "current"] = "previous"  # eq. 5 as printed: h_modal^{t-1}
    single_hidden: int = 50  # not in the paper: ~ the layered model's parameter count
    # Left open by the paper (docs/notebook/recipe-search.md): the softmax temperature (null =
    # sqrt(P), as
    # printed; 1 lets the heads find small objects) and the spread of the initial queries.
    attention_temperature: float | None = 1.0
    attention_normalize: bool = False  # cosine logits in [-1/tau, 1/tau] (attention.py)
    query_init_std: float = 1.0
    # Every head's query rescaled to this L2 norm (null: unbounded, as printed). The Active MLP's
    # output otherwise grows to norm 50-170 under lr 3e-3 (Passive queries stay at 3-4.5) and
    # every heatmap turns one-hot on a fixed cell (docs/notebook/recipe-search.md, "query norm").
    query_norm: float | None = None
    fcn_padding: Literal["zeros", "replicate"] = "zeros"  # FCN1/FCN2 border padding
    # FCN2's last layer: "linear" (as printed) or "tanh", which bounds V_feat (and so a_feat, a
    # convex combination of it) to (-1, 1). Linear values reach |a_feat| ~10-40 with large
    # constant offsets, and the Layered feature LSTM, whose input they are, saturates: cell
    # states up to 60, a sixth to half of its units pinned at |h| ~1
    # (docs/notebook/recipe-search.md).
    value_activation: Literal["linear", "tanh"] = "linear"
    # joint_residual, action_chunk, chunk_decay: the command readout (chunking.CommandReadout)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_signs(self, positive=("heads", "q_dim", "v_dim", "kernel", "stride",
                                    "modal_hidden", "shared_hidden", "single_hidden"))
        if self.strides and (len(self.strides) != len(self.fcn_hidden) + 1
                             or not all(int(v) >= 1 for v in self.strides)):
            raise ValueError(f"strides must be empty (stride {self.stride} at every layer) or "
                             f"one stride >= 1 per FCN layer ({len(self.fcn_hidden) + 1}), got "
                             f"{list(self.strides)}")
        if self.query not in ("active", "passive"):
            raise ValueError(f"query must be 'active' or 'passive', got {self.query!r}")
        if self.predictor not in ("layered", "single"):
            raise ValueError(f"predictor must be 'layered' or 'single', got {self.predictor!r}")
        if self.attention_temperature is not None and self.attention_temperature <= 0:
            raise ValueError(f"attention_temperature must be > 0 or null (sqrt(P)), got "
                             f"{self.attention_temperature}")
        if self.query_init_std < 0:
            raise ValueError(f"query_init_std must be >= 0, got {self.query_init_std}")
        if self.query_norm is not None and self.query_norm <= 0:
            raise ValueError(f"query_norm must be > 0 or null (unbounded), got {self.query_norm}")
        if self.value_activation not in VALUE_ACTIVATIONS:
            raise ValueError(f"value_activation must be one of {', '.join(VALUE_ACTIVATIONS)}, "
                             f"got {self.value_activation!r}")


VARIANTS: dict[str, ModelConfig] = {
    "active_layered": ModelConfig(query="active", predictor="layered"),  # the proposed model
    "active_single": ModelConfig(query="active", predictor="single"),
    "passive_layered": ModelConfig(query="passive", predictor="layered"),
    "passive_single": ModelConfig(query="passive", predictor="single"),
}


class VisuomotorAttentionModel(nn.Module):
    """Encoder (FCN1, FCN2) + attention + query source + predictor, chosen by ``cfg``."""

    def __init__(self, cfg: ModelConfig, joint_dim: int,
                 frame: FrameCentering | None = None) -> None:
        super().__init__()
        self.cfg, self.joint_dim = cfg, joint_dim
        self.frame = frame  # input-frame centering (dava_core.models.frame), or None
        n = cfg.heads
        fcn = dict(hidden=cfg.fcn_hidden, kernel=cfg.kernel, stride=cfg.strides or cfg.stride,
                   padding_mode=cfg.fcn_padding)
        self.fcn_key = FCN(n * cfg.q_dim, **fcn)  # FCN1 -> K
        self.fcn_value = FCN(n * cfg.v_dim, **fcn)  # FCN2 -> V
        self.attention = SpatialAttention(n, cfg.q_dim, cfg.v_dim, cfg.attention_temperature,
                                          cfg.attention_normalize)
        feat_dim, coord_dim = n * cfg.v_dim, n * 2
        self.predictor: LayeredPredictor | SinglePredictor
        if cfg.predictor == "layered":
            self.predictor = LayeredPredictor(feat_dim, coord_dim, joint_dim, cfg.modal_hidden,
                                              cfg.shared_hidden, cfg.shared_input,
                                              joint_outputs=cfg.readout_size(joint_dim))
        else:
            self.predictor = SinglePredictor(feat_dim, coord_dim, joint_dim, cfg.single_hidden,
                                             joint_outputs=cfg.readout_size(joint_dim))
        qcls = ActiveQuery if cfg.query == "active" else PassiveQuery
        self.query = qcls(self.predictor.query_state_dim, n, cfg.q_dim, hidden=cfg.query_hidden,
                          bias_std=cfg.query_init_std, norm=cfg.query_norm)
        self.apply(keras_init)
        self.query.reset_query_bias()  # after keras_init, which zeroes every bias

    # ------------------------------------------------------------------ helpers
    def attention_parameters(self) -> list[nn.Parameter]:
        """What decides where the heads look: FCN1 (the keys) and the query source."""
        return [*self.fcn_key.parameters(), *self.query.parameters()]

    def _ref(self) -> Tensor:
        return self.fcn_key.net[0].weight

    def init_state(self, batch_size: int) -> State:
        """Zero LSTM states on the model's device: the initial (= neutral) state."""
        return self.predictor.init_state(batch_size, self._ref())

    def encode(self, images: Tensor) -> tuple[Tensor, Tensor, tuple[int, int]]:
        """FCN1/FCN2 over ``(..., 3, H, W)`` -> K ``(..., N, q, P)``, V ``(..., N, P, v)``."""
        lead = images.shape[:-3]

        def fcns(flat: Tensor) -> tuple[Tensor, Tensor]:
            if self.frame is not None:
                flat = self.frame(flat)
            return self.fcn_key(flat), self.fcn_value(flat)

        if images.dim() == 5:  # (B, T, ...): a frame repeated in time is encoded once
            k, v = per_distinct_frame(fcns, images)
        else:
            k, v = fcns(images.reshape(-1, *images.shape[-3:]))
        if self.cfg.value_activation == "tanh":
            v = torch.tanh(v)
        hw = (k.shape[-2], k.shape[-1])
        k = self.attention.split_key(k.reshape(*lead, *k.shape[1:]))
        v = self.attention.split_value(v.reshape(*lead, *v.shape[1:]))
        return k, v, hw

    def _outputs(self, readout_in: Tensor, att_feat: Tensor, att_coord: Tensor, heat: Tensor,
                 query: Tensor, state_vec: Tensor, hw: tuple[int, int], joint_in: Tensor
                 ) -> dict[str, Tensor]:
        feat_pred, coord_pred, joint_pred = self.predictor.readout(readout_in)
        joints = self.cfg.split(joint_pred, self.joint_dim, joint_in)
        n = self.cfg.heads
        return {
            **joints,  # "joint" (, "joint_chunk" with an action chunk)
            "feat_pred": feat_pred.reshape(*feat_pred.shape[:-1], n, self.cfg.v_dim),
            "coord_pred": coord_pred.reshape(*coord_pred.shape[:-1], n, 2),
            "feat": att_feat,
            "coords": att_coord,
            "heatmaps": heat.reshape(*heat.shape[:-1], *hw),
            "query": query,
            "state": state_vec,
        }

    # ------------------------------------------------------------------ shared step
    def _attend_and_update(self, k: Tensor, v: Tensor, jproj: list[Tensor], state: State,
                           fused: list, hw: tuple[int, int]):
        """Query from the previous state, attention on this frame, predictor update."""
        q = self.query(self.predictor.query_input(state))
        att = self.attention(k, v, q, hw)
        bank = self.predictor.bank
        state = bank.step(att.feat.flatten(1), att.coord.flatten(1), jproj, state, fused)
        return q, att, state

    # ------------------------------------------------------------------ closed loop
    def step(self, image: Tensor, joint: Tensor, state: State) -> tuple[dict[str, Tensor], State]:
        """One step: image ``(B, 3, H, W)`` in [0, 1], joint ``(B, J)`` normalised."""
        k, v, hw = self.encode(image)
        bank = self.predictor.bank
        fused = bank.fused()
        q, att, state = self._attend_and_update(k, v, bank.project_joint(joint, fused), state,
                                                fused, hw)
        out = self._outputs(self.predictor.readout_input(state), att.feat, att.coord,
                            att.heatmap, q, self.predictor.state_vector(state), hw, joint)
        return out, state

    # ------------------------------------------------------------------ teacher forcing
    def forward(self, images: Tensor, joints: Tensor) -> dict[str, Tensor]:
        """images ``(B, T, 3, H, W)`` in [0, 1], joints ``(B, T, J)`` -> dict of ``(B, T, ...)``."""
        return self.forward_from(images, joints, None)[0]

    def forward_from(self, images: Tensor, joints: Tensor, state: State | None
                     ) -> tuple[dict[str, Tensor], State]:
        """:meth:`forward` from ``state`` (None: :meth:`init_state`), and the state after the
        last step: a window of a longer sequence (truncated BPTT, dava_core.data.windows)."""
        b, t = images.shape[:2]
        k, v, hw = self.encode(images)  # the one FCN call over all B*T frames
        bank = self.predictor.bank
        fused = bank.fused()  # block weights assembled once per sequence
        jproj = bank.project_joint(joints, fused)  # teacher-forced joints: all steps at once
        if state is None:
            state = self.init_state(b)
        hs, cs = [], []
        # Per-step views by unbind, not k[:, i]: the backward of T selects writes T full-size
        # zero gradients and adds them up (a third of a training step, measured); unbind's
        # backward stacks the T slices once. The same values either way.
        jsteps = list(zip(*(p.unbind(1) for p in jproj), strict=True))  # T tuples, one per block
        if self.query.depends_on_state:
            fl, cl, hl, ql = [], [], [], []
            for k_t, v_t, j_t in zip(k.unbind(1), v.unbind(1), jsteps, strict=True):
                q, att, state = self._attend_and_update(k_t, v_t, list(j_t), state, fused, hw)
                fl.append(att.feat), cl.append(att.coord), hl.append(att.heatmap), ql.append(q)
                hs.append(state[0]), cs.append(state[1])
            feats, coords = torch.stack(fl, 1), torch.stack(cl, 1)
            heats, queries = torch.stack(hl, 1), torch.stack(ql, 1)
        else:
            # Passive: the query ignores the state, so attention runs over all steps at once.
            queries = self.query(state[0]).unsqueeze(1).expand(b, t, -1, -1)
            att = self.attention(k, v, queries, hw)
            feats, coords, heats = att.feat, att.coord, att.heatmap
            ff, cf = feats.flatten(2), coords.flatten(2)
            for f_t, c_t, j_t in zip(ff.unbind(1), cf.unbind(1), jsteps, strict=True):
                state = bank.step(f_t, c_t, list(j_t), state, fused)
                hs.append(state[0]), cs.append(state[1])
        h_all, c_all = torch.stack(hs, 1), torch.stack(cs, 1)
        # The readout does not feed back, so it runs once over all steps.
        out = self._outputs(self.predictor.readout_input((h_all.flatten(0, 1), c_all)
                                                         ).reshape(b, t, -1),
                            feats, coords, heats, queries, torch.cat([h_all, c_all], -1), hw,
                            joints)
        return out, state
