"""The closed-loop policy interface (DESIGN.md "Contracts"), batched and in RAW units.

::

    policy = load_policy("outputs/.../last.ckpt", device="cpu", joint_dim=8)
    policy.reset(batch_size=B)
    for t in range(horizon):
        next_joint, info = policy.step(image, joint)  # uint8 (B,H,W,3), float32 (B,J) raw
        # next_joint: float32 (B,J) raw (rad, gripper m); info: dict of numpy arrays, for the
        # attention models "coords" (B,N,2) in [0,1] (x=col, y=row) and "heatmaps" (B,N,h,w)

Normalisation (the training split's statistics, carried in the checkpoint) is applied on the
way in and undone on the way out, in float64.

``joint_feedback`` (eval.joint_feedback, ``dava-eval --joint-feedback``) is a closed-loop input
filter, eipl's against drift: the model sees ``a x measured joints + (1 - a) x its own previous
command`` (raw units; the first step sees the measured joints). 1 (the default) = the measured
joints, as in training's teacher forcing.

``joint_input`` (eval.joint_input, ``dava-eval --joint-input``): ``measured`` (the default) or
``held``, where the model sees the first step's measured joints at every step, as in the
training sequences that joint dropout holds (``data.augment.joint_dropout``, 0.7 in the quick
recipe): the motion is then read from the images and the model's own state alone, and an
error in the measured joints is not fed back.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from torch import Tensor

from dava_core.data.normalize import Normalizer
from dava_core.models.chunking import TemporalEnsemble
from dava_core.models.lightning_module import _META_KEY, SequenceLightningModule
from dava_core.models.registry import build_module

JOINT_INPUTS = ("measured", "held")


def closed_loop_input_problem(joint_feedback: float, joint_input: str, *,
                              feedback_key: str = "joint_feedback",
                              input_key: str = "joint_input") -> str | None:
    """What is wrong with a closed-loop input setting, or None when it is valid.

    The one check behind :class:`ModelPolicy`, ``eval.*`` config validation and ``dava-eval``'s
    flags; each caller names its own keys, so the message names what the user typed."""
    if not 0.0 <= float(joint_feedback) <= 1.0:
        return (f"{feedback_key}={joint_feedback}: must be in [0, 1] (1 = the measured joints, "
                "as in training)")
    if joint_input not in JOINT_INPUTS:
        return f"{input_key}={joint_input!r}: valid: {', '.join(JOINT_INPUTS)}"
    if joint_input == "held" and float(joint_feedback) < 1.0:
        return (f"{input_key}=held with {feedback_key}={joint_feedback}: a held input has no "
                f"measured joints to filter; leave {feedback_key} at 1")
    return None

# Keys of a model's step output that are internal, not attention info for a rollout.
_NOT_INFO = ("joint", "joint_chunk", "state")


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, not a dava model, or does not fit the robot."""


@runtime_checkable
class Policy(Protocol):
    """What a rollout needs from any model (proposed, ablations, baselines, scripted expert)."""

    def reset(self, batch_size: int) -> None:
        """Start ``batch_size`` new episodes (initial recurrent state)."""

    def step(self, image: np.ndarray, joint: np.ndarray
             ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """image uint8 (B,H,W,3), joint float32 (B,J) raw -> next joint command (B,J) raw, info."""


class StepModel(Protocol):
    """What a module's ``.model`` implements for :class:`ModelPolicy` (normalised units)."""

    def init_state(self, batch_size: int) -> Any: ...

    def step(self, image: Tensor, joint: Tensor, state: Any) -> tuple[dict[str, Tensor], Any]: ...


class ModelPolicy:
    """Wraps a trained :class:`SequenceLightningModule` as a :class:`Policy` (no grad, eval)."""

    def __init__(self, module: SequenceLightningModule, device: str | torch.device = "cpu",
                 joint_feedback: float = 1.0, joint_input: str = "measured") -> None:
        problem = closed_loop_input_problem(joint_feedback, joint_input)
        if problem:
            raise ValueError(problem)
        self.joint_feedback = float(joint_feedback)
        self.joint_input = joint_input
        self._previous: np.ndarray | None = None
        self._held: np.ndarray | None = None  # the first step's joints (joint_input='held')
        self.device = torch.device(device)
        self.module = module.to(self.device).eval()
        self.model: StepModel = module.model
        self.normalizer: Normalizer = module.normalizer
        self.joint_dim = module.joint_dim
        self._state: Any = None
        self._batch: int | None = None
        # a model trained with an action chunk is run through its temporal ensemble
        # (dava_core.models.chunking): the command at t averages every prediction made for t
        cfg = getattr(self.model, "cfg", None)  # the model's own validated config
        chunk = int(getattr(cfg, "action_chunk", 1))
        self.ensemble = TemporalEnsemble(chunk, cfg.chunk_decay) if chunk > 1 else None

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of the images the checkpoint was trained on (the evaluator renders these)."""
        size = self.module.hparams.get("image_size") or (64, 64)
        return int(size[0]), int(size[1])

    def reset(self, batch_size: int) -> None:
        self._batch = int(batch_size)
        self._previous = None
        self._held = None
        if self.ensemble is not None:
            self.ensemble.reset()
        with torch.no_grad():
            self._state = self.model.init_state(self._batch)

    def _check(self, image: np.ndarray, joint: np.ndarray) -> None:
        if self._batch is None:
            raise RuntimeError("call policy.reset(batch_size) before policy.step(...)")
        if image.dtype != np.uint8 or image.ndim != 4 or image.shape[-1] != 3:
            raise ValueError(f"image must be uint8 (B,H,W,3), got {image.dtype} {image.shape}")
        if joint.ndim != 2 or joint.shape[1] != self.joint_dim:
            raise ValueError(f"joint must be (B,{self.joint_dim}) raw units, got {joint.shape}; "
                             f"this checkpoint was trained on {self.joint_dim} joints")
        if image.shape[0] != self._batch or joint.shape[0] != self._batch:
            raise ValueError(f"batch of image {image.shape[0]} / joint {joint.shape[0]} differs "
                             f"from reset(batch_size={self._batch})")

    @torch.no_grad()
    def step(self, image: np.ndarray, joint: np.ndarray
             ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        image, joint = np.asarray(image), np.asarray(joint)
        self._check(image, joint)
        if self.joint_input == "held":
            if self._held is None:
                self._held = joint.astype(np.float32, copy=True)
            joint = self._held
        elif self.joint_feedback < 1.0 and self._previous is not None:
            a = self.joint_feedback
            joint = (a * joint.astype(np.float64) + (1 - a) * self._previous).astype(np.float32)
        img, jn = self.normalizer.model_inputs(image, joint)
        out, self._state = self.model.step(img.to(self.device), jn.to(self.device), self._state)
        if self.ensemble is not None:
            next_norm = self.ensemble.step(out["joint_chunk"].detach().cpu()).numpy()
        else:
            next_norm = out["joint"].detach().cpu().numpy()
        next_raw = self.normalizer.denormalize_joint_np(next_norm).astype(np.float32)
        self._previous = next_raw.astype(np.float64)
        info = {k: v.detach().cpu().numpy() for k, v in out.items() if k not in _NOT_INFO}
        if "state" in out:  # every LSTM's h and c, (B, S): the rollout can record them
            info["state/lstm"] = out["state"].detach().cpu().numpy()
        return next_raw, info


def load_module(ckpt_path: str | os.PathLike[str],
                map_location: str | torch.device = "cpu") -> SequenceLightningModule:
    """Rebuild a trained module from a Lightning checkpoint, loading with ``weights_only=True``."""
    path = Path(ckpt_path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist; train a model first "
                              "(dava_core.training.train.fit_model) or pass the path of its "
                              "last.ckpt")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # noqa: BLE001 - truncated zip, pickle, I/O errors alike
        raise CheckpointError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {exc}); "
                              "it is truncated, corrupt or not a torch checkpoint - copy it "
                              "again or re-train") from exc
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt or "hyper_parameters" not in ckpt:
        raise CheckpointError(f"checkpoint {path} is not a Lightning checkpoint (no state_dict / "
                              "hyper_parameters); pass a .ckpt written by fit_model")
    hp = dict(ckpt["hyper_parameters"])
    name = hp.get("model_name")
    if name is None or "joint_dim" not in hp:
        raise CheckpointError(f"checkpoint {path} was not written by a dava "
                              "SequenceLightningModule (no model_name/joint_dim in its "
                              "hyper_parameters); pass a checkpoint trained with fit_model")
    try:
        module = build_module(name, **hp)
    except (ValueError, TypeError) as exc:
        raise CheckpointError(f"checkpoint {path} (model {name!r}) cannot be rebuilt: {exc}; "
                              "install/import the package that registers it") from exc
    meta = ckpt.get(_META_KEY, {})
    cls = type(module)
    built = f"{cls.__module__}.{cls.__qualname__}"
    if _moved(meta.get("class")) not in (None, built):
        raise CheckpointError(f"checkpoint {path} holds class {meta['class']}, but model "
                              f"{name!r} now builds {built}; load it with the code that wrote it")
    try:
        module.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint {path} does not match model {name!r} ({exc}); "
                              "it was written by other code or another config") from exc
    return module


# Modules renamed when dava_core was split by concern: checkpoints written before name the old
# path of the same class.
MOVED_MODULES = {"dava_core.family": "dava_core.models.family"}


def _moved(class_path: str | None) -> str | None:
    if class_path is None:
        return None
    module, _, name = class_path.rpartition(".")
    return f"{MOVED_MODULES.get(module, module)}.{name}"


def load_policy(ckpt_path: str | os.PathLike[str], device: str | torch.device = "cpu",
                joint_dim: int | None = None, joint_feedback: float = 1.0,
                joint_input: str = "measured") -> ModelPolicy:
    """Checkpoint -> :class:`ModelPolicy`. ``joint_dim``: the robot's, checked if given;
    ``joint_feedback``: the closed-loop input filter (1 = the measured joints);
    ``joint_input``: ``measured`` or ``held`` (the first step's joints at every step)."""
    module = load_module(ckpt_path, map_location="cpu")
    if joint_dim is not None and module.joint_dim != joint_dim:
        raise CheckpointError(f"checkpoint {ckpt_path} was trained on {module.joint_dim} joints, "
                              f"the robot has {joint_dim}; use a checkpoint trained on a dataset "
                              "of this robot")
    return ModelPolicy(module, device, joint_feedback=joint_feedback, joint_input=joint_input)
