"""The optimisation and Lightning Trainer settings as one typed config: :class:`TrainerConfig`
(the Hydra group ``trainer``).

The dataclass is both the Hydra schema (``dava_core.experiments.config.DavaConfig`` holds it)
and what :func:`dava_core.training.train.fit_model` takes. Each value is checked here, once,
with the checks of the parts that own them (the optimiser's in
:func:`dava_core.models.lightning_module.check_optimiser`, truncated BPTT's in
:func:`dava_core.data.windows.check_tbptt`); a message starts with the key's name under
``trainer.`` (the Hydra app prefixes ``trainer.``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dava_core.data.config import typed_config
from dava_core.data.windows import check_tbptt
from dava_core.models.lightning_module import check_optimiser
from dava_core.training.precision import PRECISIONS


@dataclass
class TrainerConfig:
    """Adam (paper Section IV-B: lr 1e-3) and the Lightning Trainer."""

    max_epochs: int = 15000
    lr: float = 0.001
    lr_schedule: str = "constant"  # constant | cosine (per epoch, to lr * lr_min_ratio)
    lr_min_ratio: float = 0.01
    attention_lr_scale: float = 1.0  # x lr for keys + queries (models with attention_parameters)
    adam_beta2: float = 0.999  # Adam's second-moment decay (torch's default; 0.99 adapts faster)
    gradient_clip_val: float | None = None
    # > 0: truncated BPTT, every training batch cut into windows of this many steps, one update
    # each, the recurrent state carried across (dava_core.data.windows); 0: whole sequences
    tbptt_steps: int = 0
    accelerator: str = "auto"
    devices: int = 1
    precision: str = "32-true"  # auto: bf16-mixed where native, else 32-true (resolved at start)
    deterministic: bool = True
    val_every_n_epochs: int = 10
    checkpoint_every_n_epochs: int = 50
    progress_bar: bool | None = None  # None: a progress bar only on an interactive terminal
    # > 0: after this many epochs, a fit whose attention heads cannot tell where the bottle is
    # (attention/object_r2 < restart_min_object_r2, the check dava-train passes to fit_model)
    # starts again from a new initialisation, at most max_restarts times
    # (dava_core.training.restart); 0: never
    restart_check_epoch: int = 0
    restart_min_object_r2: float = 0.05
    max_restarts: int = 2

    def __post_init__(self) -> None:
        if isinstance(self.max_epochs, bool) or not int(self.max_epochs) >= 1:
            raise ValueError(f"max_epochs must be a positive number of epochs, got "
                             f"{self.max_epochs!r}")
        check_optimiser(self.lr, self.lr_schedule, self.lr_min_ratio, self.attention_lr_scale,
                        self.adam_beta2)
        # the value only: whether the data's batches allow windows is the data module's check
        check_tbptt(self.tbptt_steps, bucketed=True)
        if self.gradient_clip_val is not None and not float(self.gradient_clip_val) > 0:
            raise ValueError(f"gradient_clip_val must be > 0 or null (no clipping), got "
                             f"{self.gradient_clip_val!r}")
        for key in ("val_every_n_epochs", "checkpoint_every_n_epochs", "devices"):
            if not int(getattr(self, key)) >= 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)!r}")
        if isinstance(self.restart_check_epoch, bool) or \
                not 0 <= int(self.restart_check_epoch) < int(self.max_epochs):
            raise ValueError(f"restart_check_epoch must be 0 (off) or an epoch before "
                             f"max_epochs={self.max_epochs}, got {self.restart_check_epoch!r}")
        if not int(self.max_restarts) >= 0:
            raise ValueError(f"max_restarts must be >= 0, got {self.max_restarts!r}")
        if not float(self.restart_min_object_r2) <= 1.0:
            raise ValueError(f"restart_min_object_r2 is an R^2 (at most 1), got "
                             f"{self.restart_min_object_r2!r}")
        if str(self.precision) not in PRECISIONS:
            raise ValueError(f"precision={self.precision!r}: valid: {', '.join(PRECISIONS)} "
                             "(auto: bf16 autocast where the hardware has it natively, else "
                             "fp32)")

    @classmethod
    def coerce(cls, value: TrainerConfig | Mapping[str, Any] | Any) -> TrainerConfig:
        """A :class:`TrainerConfig` from itself, a dict of its fields or an OmegaConf node
        (``cfg.trainer``); raises ``ValueError`` naming the first bad key."""
        return typed_config(cls, value, "trainer")
