"""Motion predictors (paper Section III-C, eq. 4-5, and the Single ablation).

Layered, literally eq. 4 and 5 (``shared_input="previous"``)::

    h_feat^t   = LSTM_feat ([A_feat^t,  h_shared^{t-1}], h_feat^{t-1})
    h_coord^t  = LSTM_coord([A_coord^t, h_shared^{t-1}], h_coord^{t-1})
    h_joint^t  = LSTM_joint([i_joint^t, h_shared^{t-1}], h_joint^{t-1})
    h_shared^t = LSTM_shared(h_modal^{t-1}, h_shared^{t-1}),  h_modal = [h_feat, h_coord, h_joint]
    (A_feat^{t+1}, A_coord^{t+1}, o_joint^{t+1}) = Linear of (h_feat^t, h_coord^t, h_joint^t)

``shared_input="current"`` feeds h_modal^t instead (eq. 5 as printed uses t-1: the default).
Single: one LSTM over [A_feat, A_coord, i_joint] with one linear readout of all three.

Speed: a step of the layered predictor is four small LSTM cells whose inputs are all known at
the start of the step (with "previous"). :class:`LSTMBank` therefore evaluates all cells of a
*stage* with ONE matmul over ``z = [A_feat, A_coord, h_all]`` against a block-structured weight
assembled (differentiably) from the ``nn.LSTMCell`` parameters once per sequence, and projects
the teacher-forced joints for all steps at once. :meth:`LSTMBank.step_reference` runs the cells
one by one, as written above; a test checks both agree.

The predictor state is ``(h, c)``, each ``(B, U)`` with the cells' units concatenated in
declaration order (layered: feat 30, coord 30, joint 30, shared 20).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
from torch import Tensor, nn

State = tuple[Tensor, Tensor]  # (h, c), each (B, U)
# PyTorch's LSTMCell rows are gates [i, f, g, o]; the fused layout is [i, f, o, g] over all
# cells of a stage, so one sigmoid covers i, f, o and one tanh covers g.
_GATE_ORDER = (0, 1, 3, 2)


@dataclass(frozen=True)
class CellSpec:
    """One LSTM: its name, units, and input sources in W_ih column order.

    Sources: "feat", "coord", "joint" (the step's inputs) or "h:<cell>" (a hidden state)."""

    name: str
    hidden: int
    inputs: tuple[str, ...]


class FusedStage(NamedTuple):
    start: int  # first unit of the stage in h
    stop: int
    w_z: Tensor  # (4*Us, F+C+U) over z = [feat, coord, h]
    w_j: Tensor  # (4*Us, J)
    bias: Tensor  # (4*Us,)


class LSTMBank(nn.Module):
    """A set of LSTM cells updated in ``stages`` (cells of a stage read the state before it)."""

    def __init__(self, dims: dict[str, int], cells: list[CellSpec], stages: list[list[str]]
                 ) -> None:
        super().__init__()
        self.specs = {c.name: c for c in cells}
        self.dims = dims
        self.cells = nn.ModuleDict()
        self.offset: dict[str, int] = {}
        u = 0
        for c in cells:
            self.offset[c.name] = u
            u += c.hidden
        self.units = u
        f, co = dims["feat"], dims["coord"]
        self._zpos = {"feat": (0, f), "coord": (f, f + co)}
        for c in cells:
            self._zpos[f"h:{c.name}"] = (f + co + self.offset[c.name],
                                         f + co + self.offset[c.name] + c.hidden)
        for c in cells:
            self.cells[c.name] = nn.LSTMCell(sum(self._width(s) for s in c.inputs), c.hidden)
        order = [c.name for c in cells]
        self.stages = stages
        for stage in stages:  # stage cells must be contiguous units, in declaration order
            idx = [order.index(n) for n in stage]
            if idx != list(range(idx[0], idx[0] + len(idx))):
                raise ValueError(f"stage {stage} is not a contiguous run of {order}")
        for si, stage in enumerate(stages):
            self._register_index_buffers(si, stage)
        self._cache: tuple[tuple, list[FusedStage]] | None = None

    def _width(self, src: str) -> int:
        if src in self.dims:
            return self.dims[src]
        return self.specs[src[2:]].hidden

    def _register_index_buffers(self, si: int, stage: list[str]) -> None:
        # Row permutation: from the cells' stacked PyTorch rows to the fused [i, f, o, g] layout.
        rows, base = [], 0
        sizes = [self.specs[n].hidden for n in stage]
        for g in _GATE_ORDER:
            for n, h in zip(stage, sizes, strict=True):
                off = base + sum(4 * s for s in sizes[:stage.index(n)])
                rows.extend(range(off + g * h, off + (g + 1) * h))
        self.register_buffer(f"_perm{si}", torch.tensor(rows, dtype=torch.long),
                             persistent=False)
        for n in stage:
            spec, col, zc, zi, jc = self.specs[n], 0, [], [], []
            for src in spec.inputs:
                w = self._width(src)
                if src == "joint":
                    jc.extend(range(col, col + w))
                else:
                    a, _ = self._zpos[src]
                    zc.extend(range(col, col + w))
                    zi.extend(range(a, a + w))
                col += w
            a, b = self._zpos[f"h:{n}"]
            for name, vals in (("zcols", zc), ("zidx", zi), ("jcols", jc),
                               ("hidx", list(range(a, b)))):
                self.register_buffer(f"_{name}_{n}", torch.tensor(vals, dtype=torch.long),
                                     persistent=False)

    # ------------------------------------------------------------------ state
    def init_state(self, batch: int, ref: Tensor) -> State:
        z = torch.zeros(batch, self.units, device=ref.device, dtype=ref.dtype)
        return z, z.clone()

    def hidden(self, state: State, name: str) -> Tensor:
        a = self.offset[name]
        return state[0][:, a:a + self.specs[name].hidden]

    # ------------------------------------------------------------------ fused path
    def fused(self) -> list[FusedStage]:
        """Stage weights assembled from the cells (differentiable; cached when grad is off)."""
        if not torch.is_grad_enabled():
            key = tuple((id(p), p._version) for p in self.parameters())
            if self._cache is not None and self._cache[0] == key:
                return self._cache[1]
            out = self._assemble()
            self._cache = (key, out)
            return out
        return self._assemble()

    def _assemble(self) -> list[FusedStage]:
        zdim = self.dims["feat"] + self.dims["coord"] + self.units
        jdim = self.dims["joint"]
        out = []
        for si, stage in enumerate(self.stages):
            wz, wj, bs = [], [], []
            for n in stage:
                cell = self.cells[n]
                w_ih, w_hh = cell.weight_ih, cell.weight_hh
                full = w_ih.new_zeros(w_ih.shape[0], zdim)
                zc = getattr(self, f"_zcols_{n}")
                if zc.numel():
                    full = full.index_add(1, getattr(self, f"_zidx_{n}"), w_ih[:, zc])
                full = full.index_add(1, getattr(self, f"_hidx_{n}"), w_hh)
                jc = getattr(self, f"_jcols_{n}")
                wj.append(w_ih[:, jc] if jc.numel() else w_ih.new_zeros(w_ih.shape[0], jdim))
                wz.append(full)
                bs.append(cell.bias_ih + cell.bias_hh)
            perm = getattr(self, f"_perm{si}")
            start = self.offset[stage[0]]
            stop = start + sum(self.specs[n].hidden for n in stage)
            out.append(FusedStage(start, stop, torch.cat(wz)[perm], torch.cat(wj)[perm],
                                  torch.cat(bs)[perm]))
        return out

    def project_joint(self, joint: Tensor, fused: list[FusedStage]) -> list[Tensor]:
        """Per stage ``joint @ W_j^T + b`` for any leading dims (all steps at once)."""
        return [torch.addmm(s.bias, joint.reshape(-1, joint.shape[-1]), s.w_j.t())
                .reshape(*joint.shape[:-1], -1) for s in fused]

    def step(self, feat: Tensor, coord: Tensor, jproj: list[Tensor], state: State,
             fused: list[FusedStage]) -> State:
        """Fused update; ``jproj[s]`` (B, 4*Us) from :meth:`project_joint` for this step."""
        h, c = state
        for s, jp in zip(fused, jproj, strict=True):
            z = torch.cat([feat, coord, h], -1)
            gates = torch.addmm(jp, z, s.w_z.t())
            us = s.stop - s.start
            sig = torch.sigmoid(gates[:, :3 * us])
            g = torch.tanh(gates[:, 3 * us:])
            i, f, o = sig[:, :us], sig[:, us:2 * us], sig[:, 2 * us:]
            c_new = f * c[:, s.start:s.stop] + i * g
            h_new = o * torch.tanh(c_new)
            if us == self.units:
                h, c = h_new, c_new
            else:
                h = torch.cat([h[:, :s.start], h_new, h[:, s.stop:]], -1)
                c = torch.cat([c[:, :s.start], c_new, c[:, s.stop:]], -1)
        return h, c

    # ------------------------------------------------------------------ reference path
    def step_reference(self, feat: Tensor, coord: Tensor, joint: Tensor, state: State) -> State:
        """The equations cell by cell (slow, for tests and reading)."""
        h, c = state
        src = {"feat": feat, "coord": coord, "joint": joint}
        for stage in self.stages:
            hs, cs = [], []
            for n in stage:
                spec = self.specs[n]
                x = torch.cat([src[s] if s in src else self.hidden((h, c), s[2:])
                               for s in spec.inputs], -1)
                a = self.offset[n]
                hn, cn = self.cells[n](x, (h[:, a:a + spec.hidden], c[:, a:a + spec.hidden]))
                hs.append(hn), cs.append(cn)
            a = self.offset[stage[0]]
            b = a + sum(self.specs[n].hidden for n in stage)
            h = torch.cat([h[:, :a], *hs, h[:, b:]], -1)
            c = torch.cat([c[:, :a], *cs, c[:, b:]], -1)
        return h, c


class _Predictor(nn.Module):
    """Shared plumbing: a bank, the query-state cell and time-independent readouts."""

    bank: LSTMBank
    query_cell: str

    def init_state(self, batch: int, ref: Tensor) -> State:
        return self.bank.init_state(batch, ref)

    def query_input(self, state: State) -> Tensor:
        """The hidden state Active's query MLP reads: h_shared (layered) or h (single)."""
        return self.bank.hidden(state, self.query_cell)

    @property
    def query_state_dim(self) -> int:
        return self.bank.specs[self.query_cell].hidden

    def state_vector(self, state: State) -> Tensor:
        """All h and c, ``(B, 2U)`` (the neutral-state loss pulls it to 0 = initial state)."""
        return torch.cat(state, -1)


class LayeredPredictor(_Predictor):
    """Three modal LSTMs (feature, coordinate, joint) under a shared LSTM, eq. 4-5."""

    def __init__(self, feat_dim: int, coord_dim: int, joint_dim: int, modal_hidden: int = 30,
                 shared_hidden: int = 20,
                 shared_input: Literal["previous", "current"] = "previous",
                 joint_outputs: int | None = None) -> None:
        super().__init__()
        if shared_input not in ("previous", "current"):
            raise ValueError(f"shared_input must be 'previous' or 'current', got {shared_input!r}")
        m, s = modal_hidden, shared_hidden
        cells = [CellSpec("feat", m, ("feat", "h:shared")),
                 CellSpec("coord", m, ("coord", "h:shared")),
                 CellSpec("joint", m, ("joint", "h:shared")),
                 CellSpec("shared", s, ("h:feat", "h:coord", "h:joint"))]
        stages = ([["feat", "coord", "joint", "shared"]] if shared_input == "previous"
                  else [["feat", "coord", "joint"], ["shared"]])
        self.bank = LSTMBank({"feat": feat_dim, "coord": coord_dim, "joint": joint_dim},
                             cells, stages)
        self.query_cell = "shared"
        self.m = m
        self.out_feat = nn.Linear(m, feat_dim)
        self.out_coord = nn.Linear(m, coord_dim)
        # joint_outputs: joint_dim x the action chunk (dava_core.models.chunking)
        self.out_joint = nn.Linear(m, joint_outputs or joint_dim)

    def readout_input(self, state: State) -> Tensor:
        return state[0][:, :3 * self.m]  # [h_feat, h_coord, h_joint]

    def readout(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        m = self.m
        return (self.out_feat(x[..., :m]), self.out_coord(x[..., m:2 * m]),
                self.out_joint(x[..., 2 * m:]))


class SinglePredictor(_Predictor):
    """One LSTM over [A_feat, A_coord, joint] predicting all three (the Single ablation)."""

    def __init__(self, feat_dim: int, coord_dim: int, joint_dim: int, hidden: int = 50,
                 joint_outputs: int | None = None) -> None:
        super().__init__()
        self.bank = LSTMBank({"feat": feat_dim, "coord": coord_dim, "joint": joint_dim},
                             [CellSpec("single", hidden, ("feat", "coord", "joint"))],
                             [["single"]])
        self.query_cell = "single"
        self.dims = (feat_dim, coord_dim, joint_dim)
        self.out = nn.Linear(hidden, feat_dim + coord_dim + (joint_outputs or joint_dim))

    def readout_input(self, state: State) -> Tensor:
        return state[0]

    def readout(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        f, c, _ = self.dims
        y = self.out(x)
        return y[..., :f], y[..., f:f + c], y[..., f + c:]
