"""``fit_model``: one training run (the Hydra app composes a config and calls this).

::

    ckpt, trainer = fit_model("active_layered", "data/demos.h5", "outputs/run0",
                              max_epochs=15000, seed=0)
    policy = dava_core.evaluation.policy.load_policy(ckpt)
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, RichProgressBar
from lightning.pytorch.loggers import Logger

from dava_core.data.datamodule import DemoDataModule
from dava_core.models.registry import build_module


def fit_model(
    model_name: str,
    data_path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    max_epochs: int,
    seed: int = 0,
    *,
    model: dict[str, Any] | None = None,
    loss: dict[str, Any] | None = None,
    lr: float = 1e-3,
    lr_schedule: str = "constant",
    lr_min_ratio: float = 0.01,
    attention_lr_scale: float = 1.0,
    batch_size: int = 5,
    frame_gain: float = 0.0,
    joint_range: Sequence[float] = (0.1, 0.9),
    augment: dict[str, float | int] | None = None,
    bucket_by_length: bool = False,
    motion_repeat: dict[str, int] | None = None,
    gradient_clip_val: float | None = None,
    tbptt_steps: int = 0,
    checkpoint_every_n_epochs: int = 1,
    val_every_n_epochs: int = 1,
    accelerator: str = "auto",
    devices: int | str = 1,
    logger: Logger | bool = False,
    callbacks: Sequence[Callback] = (),
    progress_bar: bool = True,
    trainer_kwargs: dict[str, Any] | None = None,
    ckpt_path: str | os.PathLike[str] | None = None,
) -> tuple[Path, L.Trainer]:
    """Train registered model ``model_name`` on the HDF5 dataset at ``data_path``.

    Seeds everything with ``seed`` (data order, init, augmentation). Checkpoints go to
    ``out_dir/checkpoints``: ``last.ckpt`` (always, the primary result) plus the latest epoch.
    ``model`` / ``loss`` are the model's config dicts (e.g. ModelConfig / LossConfig fields for
    the attention family); ``accelerator="auto"`` picks CUDA when present, else CPU.
    ``frame_gain`` > 0: the model's input frames minus the training split's mean frame, times
    this gain (:mod:`dava_core.models.frame`).
    ``tbptt_steps`` > 0: truncated BPTT, each training batch cut into windows of this many
    steps, one update each (:mod:`dava_core.data.windows`; needs ``bucket_by_length``).
    ``ckpt_path``: a checkpoint to resume from (Lightning restores weights, optimiser, epoch).
    Returns ``(path of last.ckpt, trainer)``; metrics are in ``trainer.callback_metrics``.
    """
    L.seed_everything(seed, workers=True)
    out = Path(out_dir)
    dm = DemoDataModule(data_path, batch_size=batch_size, joint_range=joint_range,
                        augment=augment, bucket_by_length=bucket_by_length,
                        motion_repeat=motion_repeat, tbptt_steps=tbptt_steps)
    dm.setup("fit")
    module = build_module(model_name, joint_dim=dm.joint_dim, model=model, loss=loss, lr=lr,
                          normalizer=dm.normalizer.to_dict(), image_size=list(dm.image_size),
                          lr_schedule=lr_schedule, lr_min_ratio=lr_min_ratio,
                          attention_lr_scale=attention_lr_scale, frame_gain=frame_gain)
    if frame_gain > 0:  # the mean training frame; a resumed run's checkpoint holds the same one
        module.fit_frame_mean(dm.mean_frame())
    ckpt_cb = ModelCheckpoint(dirpath=out / "checkpoints", filename="epoch{epoch:05d}",
                              auto_insert_metric_name=False, monitor=None, save_top_k=1,
                              save_last=True, every_n_epochs=checkpoint_every_n_epochs,
                              save_on_train_epoch_end=True)
    cbs: list[Callback] = [ckpt_cb, *callbacks]
    if progress_bar:
        cbs.append(RichProgressBar())
    kwargs: dict[str, Any] = dict(
        max_epochs=max_epochs, accelerator=accelerator, devices=devices, logger=logger,
        callbacks=cbs, default_root_dir=out, gradient_clip_val=gradient_clip_val,
        enable_progress_bar=progress_bar, check_val_every_n_epoch=val_every_n_epochs,
        log_every_n_steps=1, enable_model_summary=False,
    )
    if not dm.has_val:
        kwargs["limit_val_batches"] = 0
    kwargs.update(trainer_kwargs or {})
    trainer = L.Trainer(**kwargs)
    with no_uninitialised_fill():
        trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path)
    return Path(ckpt_cb.last_model_path), trainer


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
