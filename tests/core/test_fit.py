"""Each variant can fit two short demonstrations: the joint loss falls by at least 10x."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import pytest
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.models.model import VARIANTS
from dava_core.models.registry import build_module


@pytest.fixture(scope="module")
def two_sequences(tmp_path_factory, synth_writer) -> dict[str, torch.Tensor]:
    path = synth_writer(tmp_path_factory.mktemp("fit2"), lengths=(12, 10), val_lengths=())
    dm = DemoDataModule(path, batch_size=2, shuffle=False)
    dm.setup()
    return next(iter(dm.train_dataloader()))


@pytest.mark.parametrize("name", list(VARIANTS))
def test_variant_fits_two_sequences(name: str, two_sequences) -> None:
    L.seed_everything(0)
    module = build_module(name, joint_dim=8, lr=3e-3)
    opt = module.configure_optimizers()
    history = []
    for _ in range(150):
        losses = module.compute_losses(two_sequences)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        opt.step()
        history.append(float(losses["loss_joint"].detach()))
    first, last = history[0], min(history[-10:])
    assert last * 10 <= first, f"{name}: joint loss {first:.4f} -> {last:.4f}"


def test_cosine_schedule_anneals_to_the_final_rate(tmp_path, synth_writer) -> None:
    from dava_core.training.train import fit_model

    path = synth_writer(tmp_path, lengths=(6, 6), val_lengths=())
    rates = []

    class Record(L.Callback):
        def on_train_epoch_start(self, trainer, pl_module) -> None:
            rates.append(trainer.optimizers[0].param_groups[0]["lr"])

    fit_model("passive_single", {"path": path, "batch_size": 2},
              {"max_epochs": 4, "lr": 1e-2, "lr_schedule": "cosine", "lr_min_ratio": 0.1,
               "accelerator": "cpu"}, tmp_path / "run", progress_bar=False, callbacks=[Record()])
    assert rates[0] == pytest.approx(1e-2)
    assert all(a > b for a, b in zip(rates, rates[1:], strict=False))  # decreasing every epoch
    assert rates[-1] > 1e-3  # ends at lr * 0.1 after the last epoch, not before it
    with pytest.raises(ValueError, match="lr_schedule"):
        build_module("passive_single", joint_dim=8, lr_schedule="step")


@pytest.mark.parametrize("name", list(VARIANTS))
def test_attention_lr_scale_gives_keys_and_queries_their_own_rate(name: str) -> None:
    module = build_module(name, joint_dim=8, lr=3e-3, attention_lr_scale=0.25)
    groups = module.configure_optimizers().param_groups
    assert [g["lr"] for g in groups] == pytest.approx([3e-3, 7.5e-4])
    att = {id(p) for p in groups[1]["params"]}
    assert att == {id(p) for p in [*module.model.fcn_key.parameters(),
                                   *module.model.query.parameters()]}
    # every parameter is optimised exactly once
    ids = [id(p) for g in groups for p in g["params"]]
    assert sorted(ids) == sorted(id(p) for p in module.parameters())
    one = build_module(name, joint_dim=8, lr=3e-3).configure_optimizers().param_groups
    assert len(one) == 1 and one[0]["lr"] == pytest.approx(3e-3)
    with pytest.raises(ValueError, match="attention_lr_scale"):
        build_module(name, joint_dim=8, attention_lr_scale=0.0)


def test_adam_beta2_reaches_the_optimiser_and_bad_values_are_refused() -> None:
    name = next(iter(VARIANTS))
    (group,) = build_module(name, joint_dim=8).configure_optimizers().param_groups
    assert group["betas"] == (0.9, 0.999)  # torch's default, the checkpoints' of before
    (group,) = build_module(name, joint_dim=8, adam_beta2=0.99).configure_optimizers().param_groups
    assert group["betas"] == (0.9, 0.99)
    for bad in (1.0, 0.0, True):
        with pytest.raises(ValueError, match="adam_beta2 must be in"):
            build_module(name, joint_dim=8, adam_beta2=bad)
    from dava_core.training.config import TrainerConfig
    with pytest.raises(ValueError, match="adam_beta2"):
        TrainerConfig(adam_beta2=1.5)


def test_training_without_the_nan_fill_gives_the_same_weights(tmp_path, synth_writer,
                                                              monkeypatch) -> None:
    """fit_model turns off torch's NaN fill of new buffers under deterministic algorithms
    (10-15% of an epoch): a debugging check that changes no value. Trained with the fill kept,
    the weights are the same bit for bit; the flag is restored after the fit."""
    import contextlib

    import dava_core.training.train as train_mod

    path = synth_writer(tmp_path, lengths=(6, 6), val_lengths=())
    seen: list[bool] = []

    class Flag(L.Callback):
        def on_train_batch_start(self, *args) -> None:
            seen.append(torch.utils.deterministic.fill_uninitialized_memory)

    def fit(run: str) -> dict[str, torch.Tensor]:
        ckpt, trainer = train_mod.fit_model(
            "active_layered", {"path": path, "batch_size": 2},
            {"max_epochs": 2, "lr": 1e-2, "accelerator": "cpu", "deterministic": True},
            tmp_path / run, progress_bar=False, callbacks=[Flag()])
        return {k: v.clone() for k, v in trainer.lightning_module.state_dict().items()}

    assert torch.utils.deterministic.fill_uninitialized_memory  # torch's default
    fast = fit("fast")
    assert seen and not any(seen)
    assert torch.utils.deterministic.fill_uninitialized_memory  # restored
    seen.clear()
    monkeypatch.setattr(train_mod, "no_uninitialised_fill", contextlib.nullcontext)
    filled = fit("filled")
    assert seen and all(seen)
    assert fast.keys() == filled.keys()
    assert all(torch.equal(fast[k], filled[k]) for k in fast)


@pytest.mark.parametrize("model, data, trainer, message", [
    ("active_layered", {"batchsize": 2}, {}, r"unknown data key\(s\) \['batchsize'\]"),
    ("active_layered", {"batch_size": 0}, {}, "batch_size must be a whole number >= 1"),
    ("active_layered", {"augment": {"image_noise": -1}}, {}, "augment.image_noise must be >= 0"),
    ("active_layered", {}, {"lr": 0}, "lr must be > 0"),
    ("active_layered", {}, {"epochs": 3}, r"unknown trainer key\(s\) \['epochs'\]"),
    ("active_layered", {}, {"tbptt_steps": 1}, "tbptt_steps must be a whole number of steps"),
    ({"name": "active_layered", "heads": 0}, {}, {}, r"model.heads must be > 0"),
    ({"name": "vanilla_fcn", "heads": 2}, {}, {}, "model.heads does not apply to model"),
    ("bogus", {}, {}, "unknown model 'bogus'"),
])
def test_fit_model_checks_its_typed_configs_before_any_work(model, data, trainer, message,
                                                            tmp_path: Path) -> None:
    """Each value is checked once, by the config class that owns it (data.config,
    training.config, the model's own classes), before the dataset is read or a folder made."""
    from dava_core.training.train import fit_model

    out = tmp_path / "run"
    with pytest.raises(ValueError, match=message):
        fit_model(model, {"path": str(tmp_path / "absent.h5"), **data},
                  {"max_epochs": 1, **trainer}, out, progress_bar=False)
    assert not out.exists()


def test_the_cluster_environment_is_given_not_detected(monkeypatch) -> None:
    """In a SLURM job Lightning's own requeue is off (submitit requeues); elsewhere the plain
    environment, so no fit warns about an unused srun where SLURM is installed."""
    from dava_core.training.train import cluster_environment
    from lightning.pytorch.plugins.environments import LightningEnvironment, SLURMEnvironment

    for key in ("SLURM_NTASKS", "SLURM_JOB_NAME"):
        monkeypatch.delenv(key, raising=False)
    assert type(cluster_environment()) is LightningEnvironment
    monkeypatch.setenv("SLURM_NTASKS", "1")
    monkeypatch.setenv("SLURM_JOB_NAME", "train_app")
    env = cluster_environment()
    assert isinstance(env, SLURMEnvironment) and env.auto_requeue is False
    monkeypatch.setenv("SLURM_JOB_NAME", "interactive")  # an salloc shell: not a batch task
    assert type(cluster_environment()) is LightningEnvironment


def test_global_grad_norm_is_the_norm_clipping_sees() -> None:
    from dava_core.training.update_monitor import global_grad_norm

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 3), torch.nn.Linear(3, 2))
    assert global_grad_norm(net) == 0.0  # no gradient yet
    net(torch.randn(5, 4)).square().sum().backward()
    want = float(torch.nn.utils.clip_grad_norm_(net.parameters(), float("inf")))
    assert global_grad_norm(net) == pytest.approx(want, rel=1e-6)


def test_the_update_monitor_logs_before_clipping_and_changes_no_weight(
        tmp_path, synth_writer, monkeypatch) -> None:
    """train/grad_norm (mean), train/grad_norm_max and train/clipped per epoch, measured before
    the Trainer clips, and train/lr; with the monitor swapped out the weights are the same bit
    for bit."""
    import dava_core.training.train as train_mod

    path = synth_writer(tmp_path, lengths=(6, 6, 6, 6), val_lengths=())

    def fit(run: str, clip: float) -> tuple[dict[str, float], dict[str, torch.Tensor]]:
        _, trainer = train_mod.fit_model(
            "passive_single", {"path": path, "batch_size": 2},
            {"max_epochs": 2, "lr": 1e-2, "accelerator": "cpu", "gradient_clip_val": clip},
            tmp_path / run, progress_bar=False)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
        return metrics, {k: v.clone() for k, v in trainer.lightning_module.state_dict().items()}

    loose, weights = fit("loose", 1e6)
    assert 0 < loose["train/grad_norm"] <= loose["train/grad_norm_max"] < 1e6
    assert loose["train/clipped"] == 0.0
    assert loose["train/lr"] == pytest.approx(1e-2)  # the constant schedule's
    tight, _ = fit("tight", 1e-9)  # every update's norm is over the limit
    assert tight["train/clipped"] == 1.0 and tight["train/grad_norm"] > 1e-9

    monkeypatch.setattr(train_mod, "UpdateMonitor", L.Callback)
    plain, plain_weights = fit("plain", 1e6)
    assert "train/grad_norm" not in plain
    assert plain_weights.keys() == weights.keys()
    assert all(torch.equal(plain_weights[k], weights[k]) for k in weights)
