"""``fit_model``: one training run (the Hydra app composes a config and calls this).

::

    ckpt, trainer = fit_model("active_layered", {"path": "data/demos.h5", "batch_size": 5},
                              {"max_epochs": 15000, "lr": 1e-3}, "outputs/run0", seed=0)
    policy = dava_core.evaluation.policy.load_policy(ckpt)
"""

from __future__ import annotations

import contextlib
import os
import shutil
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, RichProgressBar
from lightning.pytorch.loggers import Logger
from lightning.pytorch.plugins.environments import (
    ClusterEnvironment,
    LightningEnvironment,
    SLURMEnvironment,
)
from lightning.pytorch.utilities import rank_zero_info

from dava_core.data.config import DataConfig, plain_dict
from dava_core.data.datamodule import DemoDataModule
from dava_core.models.registry import build_module, split_model_keys
from dava_core.training.config import TrainerConfig
from dava_core.training.precision import resolve_precision
from dava_core.training.restart import RestartCheck, attempt_seed, read_attempt, write_attempt
from dava_core.training.update_monitor import UpdateMonitor


def fit_model(
    model: str | Mapping[str, Any],
    data: DataConfig | Mapping[str, Any],
    trainer: TrainerConfig | Mapping[str, Any],
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    *,
    logger: Logger | bool = False,
    callbacks: Sequence[Callback] = (),
    progress_bar: bool = True,
    ckpt_path: str | os.PathLike[str] | None = None,
    trainer_kwargs: dict[str, Any] | None = None,
    restart_check: Callable[[], RestartCheck] | None = None,
) -> tuple[Path, L.Trainer]:
    """Train a registered model on a demonstration dataset; the three configs as typed, checked
    once (the Hydra app passes ``cfg.model``, ``cfg.data``, ``cfg.trainer`` as they are).

    ``model``: the registry name, or ``{"name": ..., key: value, ...}`` with the model's keys
    (its ``model_config_cls`` and ``loss_config_cls`` fields; null = the default), split by
    :func:`dava_core.models.registry.split_model_keys`. ``data``: a
    :class:`~dava_core.data.config.DataConfig` or a dict / OmegaConf node of its fields
    (``path`` at least). ``trainer``: a :class:`~dava_core.training.config.TrainerConfig` or
    a dict / node of its fields. Seeds everything with ``seed`` (data order, init,
    augmentation). Checkpoints go to ``out_dir/checkpoints``: ``last.ckpt`` (always, the
    primary result) plus the latest epoch. ``ckpt_path``: a checkpoint to resume from
    (Lightning restores weights, optimiser, epoch). ``trainer_kwargs``: passed on to
    ``lightning.Trainer`` last. ``restart_check``: with ``trainer.restart_check_epoch`` > 0, a
    new :class:`~dava_core.training.restart.RestartCheck` per attempt (the Hydra app gives the
    attention probe's, :class:`dava_core.analysis.attention_targets.ObjectFoundCheck`); a
    failed check restarts the fit from the next attempt's seed. Returns ``(path of last.ckpt,
    trainer)``; metrics are in ``trainer.callback_metrics``.
    """
    name, keys = (model, {}) if isinstance(model, str) else (str(model["name"]), plain_dict(model))
    model_keys, loss_keys = split_model_keys(name, keys)
    d = DataConfig.coerce(data)
    t = TrainerConfig.coerce(trainer)
    out = Path(out_dir)
    if t.restart_check_epoch and restart_check is None:
        raise ValueError("trainer.restart_check_epoch > 0 needs a restart_check (dava-train "
                         "gives the attention probe's); set trainer.restart_check_epoch=0")
    # a resumed fit goes on with the attempt it was in (restart.json, written at each start
    # while the check is on), and max_restarts counts every attempt since the first
    first = read_attempt(out) if ckpt_path is not None else 0
    last = max(first, t.max_restarts) if t.restart_check_epoch else first
    for attempt in range(first, last + 1):
        check = None
        if attempt < last:  # the last attempt trains on whatever it finds
            check = restart_check()  # type: ignore[misc]
        if t.restart_check_epoch:
            write_attempt(out, attempt)
        ckpt, trainer = _fit_once(name, model_keys, loss_keys, d, t, out,
                                  attempt_seed(seed, attempt), logger=logger,
                                  callbacks=[*callbacks, *([check] if check else [])],
                                  progress_bar=progress_bar,
                                  ckpt_path=ckpt_path if attempt == first else None,
                                  trainer_kwargs=trainer_kwargs)
        if check is not None and check.value is not None:
            _log_restart_check(logger, attempt, check)
        if check is None or not check.failed:
            return ckpt, trainer
        # the next attempt starts from nothing: no checkpoint of this one may be resumed
        shutil.rmtree(out / "checkpoints", ignore_errors=True)
        rank_zero_info(f"dava: attempt {attempt} (seed {attempt_seed(seed, attempt)}): "
                       f"{check.name} {check.value:.3f} < {check.minimum} after "
                       f"{check.epoch} epochs; "
                       f"restarting with seed {attempt_seed(seed, attempt + 1)}")
    raise AssertionError("unreachable: the last attempt has no check")


def _log_restart_check(logger: Logger | bool, attempt: int, check: RestartCheck) -> None:
    """``restart/<the check's value, e.g. object_r2>`` (step = attempt) and ``restart/failed``
    (1 = restarted) into the run's logger: the run says which attempt its weights come from."""
    if isinstance(logger, Logger):
        logger.log_metrics({f"restart/{check.name.rpartition('/')[2]}": float(check.value),
                            "restart/failed": float(check.failed)}, step=attempt)


def _fit_once(name: str, model_keys: dict[str, Any], loss_keys: dict[str, Any], d: DataConfig,
              t: TrainerConfig, out: Path, seed: int, *, logger: Logger | bool,
              callbacks: Sequence[Callback], progress_bar: bool,
              ckpt_path: str | os.PathLike[str] | None,
              trainer_kwargs: dict[str, Any] | None) -> tuple[Path, L.Trainer]:
    """One fit of :func:`fit_model` from initialisation ``seed``."""
    L.seed_everything(seed, workers=True)
    dm = DemoDataModule.from_config(d, tbptt_steps=t.tbptt_steps)
    dm.setup("fit")
    module = build_module(name, joint_dim=dm.joint_dim, model=model_keys, loss=loss_keys,
                          lr=t.lr, normalizer=dm.normalizer.to_dict(),
                          image_size=list(dm.image_size), lr_schedule=t.lr_schedule,
                          lr_min_ratio=t.lr_min_ratio, attention_lr_scale=t.attention_lr_scale,
                          frame_gain=d.frame_gain, adam_beta2=t.adam_beta2)
    if getattr(getattr(module, "loss_config", None), "alpha_target", 0) > 0 \
            and not dm.has_uv_targets:  # before the first step, not at it
        raise ValueError(f"model.alpha_target > 0 needs the part projections "
                         f"(privileged/<part>_uv) of every training episode, which {d.path} "
                         "lacks: re-collect it with `dava-collect`, or set model.alpha_target=0")
    if d.frame_gain > 0:  # the mean training frame; a resumed run's checkpoint holds the same one
        module.fit_frame_mean(dm.mean_frame())
    if module.has_plan_prior:  # the same for a resumed run: its checkpoint holds these plans
        module.fit_plans(dm.mean_plans())
    ckpt_cb = ModelCheckpoint(dirpath=out / "checkpoints", filename="epoch{epoch:05d}",
                              auto_insert_metric_name=False, monitor=None, save_top_k=1,
                              save_last=True, every_n_epochs=t.checkpoint_every_n_epochs,
                              save_on_train_epoch_end=True)
    cbs: list[Callback] = [ckpt_cb, UpdateMonitor(), *callbacks]
    if progress_bar:
        cbs.append(RichProgressBar())
    kwargs: dict[str, Any] = dict(
        max_epochs=t.max_epochs, accelerator=t.accelerator, devices=t.devices, logger=logger,
        callbacks=cbs, default_root_dir=out, gradient_clip_val=t.gradient_clip_val,
        enable_progress_bar=progress_bar, check_val_every_n_epoch=t.val_every_n_epochs,
        log_every_n_steps=1, enable_model_summary=False, deterministic=t.deterministic,
        precision=resolve_precision(t.precision, t.accelerator),
    )
    if not dm.has_val:
        kwargs["limit_val_batches"] = 0
    kwargs["plugins"] = [cluster_environment()]
    kwargs.update(trainer_kwargs or {})
    trainer = L.Trainer(**kwargs)
    with no_uninitialised_fill(), warnings.catch_warnings():
        # Lightning checks for SLURM at every fit and, wherever `srun` is installed but this
        # process was not started by it, advises multi-process users to start it with srun; a
        # one-process fit has nothing to change (cluster_environment() says which one is used)
        warnings.filterwarnings("ignore", message="The `srun` command is available on your system")
        if ckpt_path is not None:  # a resumed run goes on in its own, so non-empty, folder
            warnings.filterwarnings("ignore",
                                    message=r"Checkpoint directory .* exists and is not empty")
        trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path)
    return Path(ckpt_cb.last_model_path), trainer


def in_slurm_job() -> bool:
    """Whether this process is a task of a SLURM batch job (as Lightning tells, without its
    warning about an unused ``srun``)."""
    return bool(os.environ.get("SLURM_NTASKS")) and \
        os.environ.get("SLURM_JOB_NAME") not in ("bash", "interactive")


def cluster_environment() -> ClusterEnvironment:
    """The Trainer's cluster environment, given rather than detected. In a SLURM job: SLURM's,
    without Lightning's own requeue on SIGUSR1 (submitit requeues a job warned of its time
    limit, sweeps/table1_slurm.yaml; two mechanisms would race). Elsewhere: the plain one
    (Lightning's detection warns on every fit wherever ``srun`` is installed)."""
    if in_slurm_job():
        return SLURMEnvironment(auto_requeue=False)
    return LightningEnvironment()


@contextlib.contextmanager
def no_uninitialised_fill() -> Iterator[None]:
    """Deterministic algorithms without their debugging fill of every new buffer.

    ``deterministic=True`` (the trainer's default here) makes torch fill each freshly allocated
    tensor with NaN (``torch.utils.deterministic.fill_uninitialized_memory``), a check against
    kernels that read memory they did not write. Here that was 10-15% of every training epoch
    (``aten::fill_`` over the FCN activations in the convolutions' backward; docs/performance.md)
    and changes no value: the weights are the same bit for bit (tests/core/test_fit.py). The
    flag is restored afterwards.
    """
    flags = torch.utils.deterministic
    before = flags.fill_uninitialized_memory
    flags.fill_uninitialized_memory = False
    try:
        yield
    finally:
        flags.fill_uninitialized_memory = before
