"""``SequenceLightningModule``: the Lightning base every dava model (baselines included) extends.

Subclass contract (two methods; everything else - optimiser, logging, normaliser, checkpoint
metadata, the closed-loop policy - comes from the base)::

    class MyModule(SequenceLightningModule):
        def build_model(self, cfg: dict) -> nn.Module:
            # cfg is the ``model=`` dict given to the constructor (saved in hparams).
            # The returned module must implement the StepModel protocol
            # (dava_core.evaluation.policy):
            #   init_state(batch_size) -> state
            #   step(image (B,3,H,W) in [0,1], joint (B,J) normalised, state)
            #       -> ({"joint": (B,J) next joint command normalised, optional "coords" (B,N,2),
            #            "heatmaps" (B,N,h,w), ...}, state)
            return MyNet(cfg, self.joint_dim)

        def compute_losses(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
            # batch: see dava_core.data.datamodule (image, joint, joint_in, mask, neutral, length).
            # Return the weighted total under "loss" plus any terms to log (unweighted).
            # Use dava_core.models.loss.masked_mse so padded steps never count.
            ...

    or, instead of ``compute_losses``, ``sequence_losses(batch, state) -> (losses, last state)``
    (``state`` None: the initial state), which also lets the model train on windows of time
    (``trainer.tbptt_steps``, :mod:`dava_core.data.windows`): each window starts from the state
    the previous window of its batch ended in, detached.

    register_model("my_model", MyModule)   # dava_core.models.registry
    fit_model("my_model", ...)             # dava_core.training.train

Constructor arguments (all plain types: hparams must load with ``torch.load(weights_only=True)``):
``model_name`` (the registry name, filled in by ``build_module``), ``joint_dim``, ``model`` and
``loss`` config dicts, ``lr`` (Adam) and ``lr_schedule`` / ``lr_min_ratio``,
``frame_gain`` (> 0: the model's input frames minus the mean training frame, times this gain,
:mod:`dava_core.models.frame`; 0: frames as they are), ``attention_lr_scale`` (the
multiplier of ``lr`` for the parameters a model's ``attention_parameters()`` returns, when it
has that method),
``normalizer`` (``Normalizer.to_dict()`` of the training
split) and ``image_size`` ([H, W], informative). Subclasses read ``self.loss_cfg`` (a dict).

Logged per epoch: ``train/<key>`` and ``val/<key>`` for every key of ``compute_losses``; and,
from ``fit_model``, each update's gradient norm and learning rate
(``dava_core.training.update_monitor``).
Gradient clipping is a Trainer setting (``gradient_clip_val``), see ``dava_core.training.train``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import lightning as L
import torch
from torch import Tensor, nn

from dava_core.data.normalize import Normalizer
from dava_core.models.frame import FrameCentering
from dava_core.models.plan_prior import PlanPrior

CHECKPOINT_FORMAT = 1
LR_SCHEDULES = ("constant", "cosine")
_META_KEY = "dava"


def check_optimiser(lr: Any, lr_schedule: Any, lr_min_ratio: Any,
                    attention_lr_scale: Any, adam_beta2: Any = 0.999) -> None:
    """The one check of the optimiser settings (this module's, and ``trainer.*`` in the Hydra
    config through :class:`dava_core.training.config.TrainerConfig`); ``ValueError`` naming the
    key."""
    if isinstance(lr, bool) or not float(lr) > 0:
        raise ValueError(f"lr must be > 0, got {lr}")
    if lr_schedule not in LR_SCHEDULES:
        raise ValueError(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, "
                         f"got {lr_schedule!r}")
    if not 0.0 <= float(lr_min_ratio) <= 1.0:
        raise ValueError(f"lr_min_ratio must be in [0, 1], got {lr_min_ratio}")
    if not float(attention_lr_scale) > 0:
        raise ValueError(f"attention_lr_scale must be > 0, got {attention_lr_scale}")
    if isinstance(adam_beta2, bool) or not 0.0 < float(adam_beta2) < 1.0:
        raise ValueError(f"adam_beta2 must be in (0, 1), got {adam_beta2}")


def _detached(state: Any) -> Any:
    """A recurrent state (a tensor, or tuples / lists of them) cut from its graph."""
    if isinstance(state, Tensor):
        return state.detach()
    if isinstance(state, (tuple, list)):
        return type(state)(_detached(s) for s in state)
    raise TypeError(f"cannot carry a recurrent state of type {type(state).__name__}")


class SequenceLightningModule(L.LightningModule):
    """Base for sequence models trained teacher-forced over whole padded demonstrations."""

    def __init__(
        self,
        model_name: str,
        joint_dim: int,
        model: dict[str, Any] | None = None,
        loss: dict[str, Any] | None = None,
        lr: float = 1e-3,
        normalizer: dict[str, Any] | None = None,
        image_size: Sequence[int] | None = None,
        lr_schedule: str = "constant",
        lr_min_ratio: float = 0.01,
        attention_lr_scale: float = 1.0,
        frame_gain: float = 0.0,
        adam_beta2: float = 0.999,
    ) -> None:
        super().__init__()
        if not float(frame_gain) >= 0:
            raise ValueError(f"frame_gain must be >= 0 (0 = frames as they are), got {frame_gain}")
        check_optimiser(lr, lr_schedule, lr_min_ratio, attention_lr_scale, adam_beta2)
        self.save_hyperparameters({
            "model_name": str(model_name),
            "joint_dim": int(joint_dim),
            "model": dict(model or {}),
            "loss": dict(loss or {}),
            "lr": float(lr),
            "normalizer": dict(normalizer) if normalizer is not None else None,
            "image_size": [int(v) for v in image_size] if image_size is not None else None,
            "lr_schedule": str(lr_schedule),
            "lr_min_ratio": float(lr_min_ratio),
            "attention_lr_scale": float(attention_lr_scale),
            "frame_gain": float(frame_gain),
            "adam_beta2": float(adam_beta2),
        })
        self.model_name = str(model_name)
        self.joint_dim = int(joint_dim)
        self.loss_cfg: dict[str, Any] = dict(loss or {})
        self.normalizer = (Normalizer.from_dict(normalizer) if normalizer is not None
                           else Normalizer.identity(self.joint_dim))
        if self.normalizer.joint_dim != self.joint_dim:
            raise ValueError(f"normalizer has {self.normalizer.joint_dim} joints, "
                             f"joint_dim is {self.joint_dim}")
        self.model = self.build_model(dict(model or {}))
        if getattr(getattr(self.model, "cfg", None), "plan_prior", False):
            # the readout's command becomes a residual on the motions' mean plans
            self.model = PlanPrior(self.model, self.joint_dim)
        if float(frame_gain) > 0 and getattr(self.model, "frame", None) is None:
            raise ValueError(f"model {self.model_name!r} does not take frame centering "
                             "(its build_model ignores frame_centering()); set frame_gain=0")

    # ------------------------------------------------------------------ the contract
    def build_model(self, cfg: dict[str, Any]) -> nn.Module:
        """Return the nn.Module (StepModel protocol) built from the ``model`` config dict."""
        raise NotImplementedError

    def compute_losses(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Return ``{"loss": weighted total, "<term>": unweighted term, ...}`` for a batch."""
        return self.sequence_losses(batch, None)[0]

    def sequence_losses(self, batch: dict[str, Tensor], state: Any
                        ) -> tuple[dict[str, Tensor], Any]:
        """``compute_losses`` of a batch whose first step follows ``state`` (None: the
        initial state), and the recurrent state after its last step."""
        raise NotImplementedError(
            f"{type(self).__name__} implements neither compute_losses nor sequence_losses "
            "(sequence_losses is the one windowed training, trainer.tbptt_steps > 0, needs)")

    def frame_centering(self) -> FrameCentering | None:
        """The input-frame centering the ``frame_gain`` hparam asks for (None when 0), for
        ``build_model`` to hand to its model (which applies it first thing in ``encode``)."""
        gain = float(self.hparams.get("frame_gain", 0.0) or 0.0)
        if gain == 0:
            return None
        size = self.hparams.get("image_size")
        if not size:
            raise ValueError("frame_gain > 0 needs image_size (the mean frame's size)")
        return FrameCentering(size, gain)

    def fit_frame_mean(self, mean: Tensor) -> None:
        """Set the model's mean frame ``(3, H, W)`` in [0, 1] (from the training split)."""
        frame = getattr(self.model, "frame", None)
        if frame is None:
            raise ValueError(f"model {self.model_name!r} was built without frame centering "
                             "(frame_gain=0)")
        frame.fit(mean)

    @property
    def has_plan_prior(self) -> bool:
        """Whether the model was built with ``plan_prior`` (its plans need :meth:`fit_plans`)."""
        return isinstance(self.model, PlanPrior)

    def fit_plans(self, plans: dict[str, Tensor]) -> None:
        """Set the plan prior's mean plans, ``{motion: (T, J)}`` normalised (the training
        split's, ``DemoDataModule.mean_plans``)."""
        if not isinstance(self.model, PlanPrior):
            raise ValueError(f"model {self.model_name!r} was built without plan_prior")
        self.model.fit(plans)

    # ------------------------------------------------------------------ Lightning plumbing
    def _shared_step(self, batch: dict[str, Tensor], stage: str,
                     losses: dict[str, Tensor] | None = None) -> Tensor:
        if losses is None:
            losses = self.compute_losses(batch)
        if "loss" not in losses:
            raise KeyError(f"{type(self).__name__}.compute_losses must return a 'loss' key, "
                           f"got {sorted(losses)}")
        bsz = int(batch["mask"].shape[0])
        for key, value in losses.items():
            self.log(f"{stage}/{key}", value.detach(), on_step=False, on_epoch=True,
                     batch_size=bsz, prog_bar=(key in ("loss", "loss_joint")))
        return losses["loss"]

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        if "window" not in batch:
            return self._shared_step(batch, "train")
        return self._shared_step(batch, "train", self._window_losses(batch))

    def _window_losses(self, batch: dict[str, Any]) -> dict[str, Tensor]:
        """Truncated BPTT (:mod:`dava_core.data.windows`): window j > 0 of a batch starts from
        the state window j - 1 ended in, detached, so no gradient crosses the cut."""
        state = None
        if batch["window"] > 0:
            carry = getattr(self, "_carry", None)
            if carry is None or carry[0] != batch["window_batch"]:
                raise RuntimeError(
                    f"window {batch['window']} of training batch {batch['window_batch']} came "
                    "without the state of the window before it; the windows of a batch must "
                    "reach training_step in order (dava_core.data.windows.WindowedLoader)")
            state = carry[1]
        losses, last = self.sequence_losses(batch, state)
        self._carry = (batch["window_batch"], _detached(last))
        return losses

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        return self._shared_step(batch, "val")

    def configure_optimizers(self) -> Any:
        """Adam at ``lr``; ``lr_schedule="cosine"`` anneals it per epoch to
        ``lr * lr_min_ratio`` at the trainer's last epoch (a small final rate takes the last
        bit of noise out of the joint commands, which a grasp needs to the centimetre).

        ``attention_lr_scale`` != 1 puts the model's ``attention_parameters()`` (what decides
        where the heads look) in their own group at ``lr * attention_lr_scale``: under Adam a
        high rate grows the keys and queries until every softmax is one-hot on a static cell
        before the predictor can say which cell matters (docs/notebook/recipe-search.md, "Training
        recipe").

        ``adam_beta2``: Adam's second-moment decay (torch's default 0.999). With 0.999 the
        estimate of a gradient's scale lags about 1000 updates, so a gradient that grows
        suddenly is divided by a stale, small scale and the step overshoots: the quick recipe's
        loss spikes. 0.99 follows the scale within about 100 updates."""
        lr = float(self.hparams["lr"])
        # a checkpoint of before the key has torch's default
        beta2 = float(self.hparams.get("adam_beta2", 0.999))
        opt = torch.optim.Adam(self.param_groups(lr), lr=lr, betas=(0.9, beta2))
        if self.hparams.get("lr_schedule", "constant") == "constant":
            return opt
        epochs = max(int(self.trainer.max_epochs or 1), 1)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=epochs, eta_min=lr * float(self.hparams.get("lr_min_ratio", 0.01)))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}

    def param_groups(self, lr: float) -> list[dict[str, Any]]:
        """Adam's parameter groups: one at ``lr``, plus the attention group when scaled."""
        scale = float(self.hparams.get("attention_lr_scale", 1.0))
        attention = getattr(self.model, "attention_parameters", None)
        if scale == 1.0 or attention is None:
            return [{"params": list(self.parameters()), "lr": lr}]
        att = list(attention())
        ids = {id(p) for p in att}
        rest = [p for p in self.parameters() if id(p) not in ids]
        return [{"params": rest, "lr": lr}, {"params": att, "lr": lr * scale}]

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        # Lets load_policy refuse a checkpoint whose registry name now builds another class.
        cls = type(self)
        checkpoint[_META_KEY] = {"format": CHECKPOINT_FORMAT,
                                 "class": f"{cls.__module__}.{cls.__qualname__}",
                                 "model_name": self.model_name}

    # ------------------------------------------------------------------ conveniences
    # (closed loop: dava_core.evaluation.policy.ModelPolicy(module); a model does not import
    # its evaluation)
    def init_state(self, batch_size: int) -> Any:
        return self.model.init_state(batch_size)
