"""Adding a model is its module, its config and one ``register_model`` call, in a package of its
own: the Hydra option, the start-up checks, training, the closed loop, the report's columns, the
sweep's cells and the roles report all follow the registry (dava_core.models.registry)."""

from __future__ import annotations

import importlib
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from dava_core.experiments import config as dc
from dava_core.experiments import report
from dava_core.experiments.roles_report import has_heads
from dava_core.models import registry
from dava_sim.dataset import Episode, write_dataset

TOY_PACKAGE = '''
"""A toy model: the frame's mean colour and the joints into one LSTM cell."""
from dataclasses import dataclass

import torch
from dava_core.models.lightning_module import SequenceLightningModule
from dava_core.models.masked import masked_mse
from dava_core.models.plain_config import PlainConfig
from dava_core.models.registry import register_model
from torch import nn


@dataclass(frozen=True)
class ToyConfig(PlainConfig):
    hidden: int = 8


@dataclass(frozen=True)
class ToyLossConfig(PlainConfig):
    pass


class ToyNet(nn.Module):
    def __init__(self, cfg, joint_dim):
        super().__init__()
        self.cell = nn.LSTMCell(3 + joint_dim, cfg.hidden)
        self.out = nn.Linear(cfg.hidden, joint_dim)

    def init_state(self, batch_size):
        z = self.out.weight.new_zeros(batch_size, self.cell.hidden_size)
        return z, z.clone()

    def step(self, image, joint, state):
        h, c = self.cell(torch.cat([image.mean((-1, -2)), joint], -1), state)
        return {"joint": self.out(h)}, (h, c)


class ToyModule(SequenceLightningModule):
    model_config_cls = ToyConfig
    loss_config_cls = ToyLossConfig

    def build_model(self, cfg):
        return ToyNet(ToyConfig.from_dict(cfg), self.joint_dim)

    def sequence_losses(self, batch, state):
        if state is None:
            state = self.model.init_state(batch["image"].shape[0])
        commands = []
        for t in range(batch["image"].shape[1]):
            out, state = self.model.step(batch["image"][:, t], batch["joint_in"][:, t], state)
            commands.append(out["joint"])
        loss = masked_mse(torch.stack(commands, 1), batch["target"], batch["mask"])
        return {"loss": loss, "loss_joint": loss}, state


register_model("toy", ToyModule, label="Toy", has_attention=False, table_position=6)
'''


@pytest.fixture
def toy_model(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """The toy package written to a temporary folder and imported (its import registers it)."""
    (tmp_path / "toy_dava_model").mkdir()
    (tmp_path / "toy_dava_model" / "__init__.py").write_text(textwrap.dedent(TOY_PACKAGE))
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.import_module("toy_dava_model")
    yield "toy"
    registry.unregister_model("toy")
    sys.modules.pop("toy_dava_model", None)


def _dataset(path: Path, size: int = 32) -> Path:
    rng = np.random.default_rng(0)
    episodes = []
    for seed in range(2):
        t = 8
        joint = rng.uniform(-0.5, 0.5, (t, 8)).astype(np.float32)
        joint[:, 7] = 0.04
        episodes.append(Episode(
            motion="picking", image=rng.integers(0, 255, (t, size, size, 3), np.uint8),
            joint=joint, action=np.concatenate([joint[1:], joint[-1:]]),
            phase=np.zeros(t, np.int8),
            privileged={"object": np.zeros((t, 3), np.float32),
                        "object_uv": np.zeros((t, 2), np.float32)},
            layout={"object": [0.0, 0.0]}, seed=seed))
    attrs = dict(mujoco_version="3.17.0", control_hz=10, physics_dt=0.002, image_height=size,
                 image_width=size, camera={"fovy": 45.0}, config={}, seed=0,
                 phase_names=["neutral"])
    return write_dataset(path, attrs, {"train": episodes, "val": episodes[:1]})


def test_a_registered_model_is_a_column_a_cell_and_an_option(toy_model: str) -> None:
    assert report.columns()[6] == ("toy", "Toy")  # after the six, before the references
    assert [m for m, _ in report.columns()][-2:] == ["expert", "mean_plan"]
    assert dc.table_models()[-1] == "toy" and dc.sweep_models()[-3] == "toy"
    assert "toy" in dc.known_models()
    assert not has_heads("toy") and has_heads("fcn_attention") and not has_heads("vanilla_fcn")
    assert dc.config_classes("toy")[0].__name__ == "ToyConfig"


def test_the_six_models_and_their_order_come_from_the_registry() -> None:
    assert dc.table_models() == ("active_layered", "vanilla_fcn", "fcn_attention",
                                 "active_single", "passive_layered", "passive_single")
    assert [label for _, label in report.columns()] == [
        "Active+Layered", "Vanilla FCN", "FCN Attention", "Active+Single", "Passive+Layered",
        "Passive+Single", "Expert", "Blind (mean plan)"]


def test_a_registered_model_trains_and_runs_the_closed_loop(toy_model: str, tmp_path: Path,
                                                            capsys) -> None:
    from dava_core.experiments.evaluate_cli import main as evaluate
    from dava_core.experiments.pipeline import fit_from_config
    from dava_core.experiments.tune.trial_config import compose

    data = _dataset(tmp_path / "toy.h5")
    cfg = compose(["experiment=smoke", "model=toy", "model.hidden=5", f"data.path={data}",
                   "trainer.max_epochs=2",
                   "eval.curve_every_n_epochs=0", "eval.attention_probe_every_n_epochs=0",
                   "data.frame_gain=0"], tmp_path / "run")
    dc.validate(cfg)
    ckpt, trainer = fit_from_config(cfg, tmp_path / "run", logger=False)
    assert trainer.global_step > 0 and ckpt.is_file()
    # the toy's own key, set on the command line, reached its network (no schema edited)
    assert trainer.lightning_module.model.cell.hidden_size == 5
    out = tmp_path / "eval"
    rc = evaluate(["--checkpoint", str(ckpt), "--motions", "picking", "--trials", "1",
                   "--horizon", "3", "--videos", "0", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert len(pd.read_csv(out / "trials.csv")) == 1


def test_register_model_checks_its_table_position() -> None:
    with pytest.raises(ValueError, match="table_position of model 'bad' must be an int"):
        registry.register_model("bad", object, table_position="1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown model 'nothing'"):
        registry.model_info("nothing")
