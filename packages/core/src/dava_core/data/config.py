"""The data settings as one typed config: :class:`DataConfig` (the Hydra group ``data``) and
its parts, :class:`AugmentConfig` and :class:`MotionRepeat`.

These dataclasses are both the Hydra schema (``dava_core.experiments.config.DavaConfig`` holds
them, so OmegaConf type-checks every ``data.*`` override) and what
:class:`dava_core.data.datamodule.DemoDataModule` is built from
(``DemoDataModule.from_config``). Each value is checked here and only here; a message starts
with the key's name under ``data.`` (the Hydra app prefixes ``data.``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any, TypeVar

from dava_sim.layouts import MOTIONS
from omegaconf import MISSING, DictConfig, OmegaConf

IMAGE_HOLD_AT = ("start", "stages")


@dataclass
class AugmentConfig:
    """Training-time augmentation; every amount 0 (off) by default.

    brightness: max absolute shift added to a whole sequence's pixels ([0, 1] units);
    contrast: max relative change of contrast about the sequence mean;
    image_noise: std of per-pixel Gaussian noise; joint_noise: std of Gaussian noise on the
    *input* joints in normalised units (targets stay clean); joint_dropout: probability that
    a sequence's input joints are all replaced by its first frame's (the neutral pose), so
    that the motion must be read from the images (teacher-forced joints reveal which motion
    is under way after a few steps, and a model can learn to rely on them alone);
    joint_hold_steps: 0 holds a dropped sequence's joints for all of it; k > 0 only for its
    first j steps, j drawn uniformly from 1..k per sequence, the demonstrated joints after. The
    closed loop starts like that: the arm has barely moved when the motion must be chosen, and
    later the joints are the model's best guide to where the arm is.
    image_hold: probability that a sequence's input *images* are held at its first frame over
    its first j steps, j drawn uniformly from 1..``image_hold_steps`` per sequence (the
    demonstrated frames after; targets unchanged). Teacher-forced, the frames after the first
    show the demonstrated arm already moving towards the bottle or the tool, so the start of a
    motion can be copied from them; in closed loop those frames show the model's own start.
    Held, the first commands must come from the first frame: from where the bottle is.
    image_hold_at: ``"start"`` holds only the first frame as above; ``"stages"`` also holds
    the last neutral frame before every later start of motion (consecutive: the pick after the
    drag starts from neutral, and where it goes must come from where the drag left the bottle),
    each over its own 1..``image_hold_steps`` steps.
    tail_hold_steps: every sequence extended by this many steps of its last frame (image,
    joints, command), in the loss: a demonstration ends at rest at neutral (holding the
    bottle), and the closed loop runs on past it (the evaluation horizon is 1.2x the
    demonstration), where a model that never saw the rest continue may do anything (measured:
    Active+Layered lifts the bottle in consecutive, then opens the gripper at steps 133-136).
    tail_hold_skip: motions whose sequences get no tail hold (their extra steps are padding,
    out of the loss). A dragging demonstration ends in the very state (neutral, the bottle
    dragged close) from which a consecutive one goes on to pick, and the two start alike: a
    rest held after the drag teaches the opposite of the pick at the same state, and a model
    that averages the two reaches short.
    """

    brightness: float = 0.0
    contrast: float = 0.0
    image_noise: float = 0.0
    joint_noise: float = 0.0
    joint_dropout: float = 0.0
    joint_hold_steps: int = 0
    image_hold: float = 0.0
    image_hold_steps: int = 0
    image_hold_at: str = "start"
    tail_hold_steps: int = 0
    tail_hold_skip: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # The one check of these amounts: the Hydra config's validation reaches it through
        # DataConfig (naming data.augment.*), and fit_model's callers get the same message
        # instead of noise with a negative std or a silent no-op.
        if self.image_hold_at not in IMAGE_HOLD_AT:
            raise ValueError(f"augment.image_hold_at must be one of {', '.join(IMAGE_HOLD_AT)}, "
                             f"got {self.image_hold_at!r}")
        for key, value in self._amounts().items():
            if not value >= 0:
                raise ValueError(f"augment.{key} must be >= 0 (0 = off), got {value!r}")
        for key in ("joint_dropout", "image_hold"):
            if getattr(self, key) > 1:
                raise ValueError(f"augment.{key} is a probability in [0, 1], got "
                                 f"{getattr(self, key)!r}")
        for key in ("joint_hold_steps", "image_hold_steps", "tail_hold_steps"):
            value = getattr(self, key)
            if float(value) != int(value):
                raise ValueError(f"augment.{key} counts steps (an integer), got {value!r}")
            setattr(self, key, int(value))
        skip = tuple(str(m) for m in (self.tail_hold_skip or ()))
        unknown = sorted(set(skip) - set(MOTIONS))
        if unknown:
            raise ValueError(f"augment.tail_hold_skip: unknown motion(s) {unknown}; valid "
                             f"motions: {', '.join(MOTIONS)}")
        self.tail_hold_skip = skip
        if self.image_hold > 0 and self.image_hold_steps < 1:
            raise ValueError(f"augment.image_hold={self.image_hold!r} needs "
                             "image_hold_steps >= 1 (how many first steps to hold)")

    def _amounts(self) -> dict[str, float]:
        """The numeric fields (every one but the ``image_hold_at`` and ``tail_hold_skip``
        choices)."""
        return {k: v for k, v in asdict(self).items()
                if k not in ("image_hold_at", "tail_hold_skip")}

    @property
    def enabled(self) -> bool:
        return any(v > 0 for v in self._amounts().values())


@dataclass
class MotionRepeat:
    """Times per epoch each training episode of a motion is taken
    (:func:`dava_core.data.datamodule.repeat_motions`; 1 = once). Two of the three motions
    start by fetching the tool, so repeating picking balances the start at the neutral pose."""

    picking: int = 1
    dragging: int = 1
    consecutive: int = 1

    def __post_init__(self) -> None:
        check_motion_repeat(asdict(self))


def check_motion_repeat(repeat: Mapping[str, Any]) -> None:
    """Every key a motion, every count a whole number >= 1 (``ValueError`` otherwise)."""
    for motion, k in repeat.items():
        if motion not in MOTIONS:
            raise ValueError(f"motion_repeat: unknown motion {motion!r}; valid motions: "
                             f"{', '.join(MOTIONS)}")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"motion_repeat.{motion} must be a whole number >= 1, got {k!r}")


def check_pick_after_drag_copies(k: Any) -> None:
    """A whole number >= 0 (``ValueError`` otherwise)."""
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"pick_after_drag_copies must be a whole number >= 0 (0 = off), got "
                         f"{k!r}")


@dataclass
class DataConfig:
    """The demonstration dataset and how batches are drawn from it."""

    name: str = "tooluse"
    path: str = MISSING  # the .h5 file; the Hydra tree sets data/<name>.h5 under paths.data_dir
    image_height: int = 64
    image_width: int = 64
    batch_size: int = 5  # episodes per batch (paper: 5)
    num_workers: int = 0  # DataLoader workers (0: the data is in memory already)
    # batches of equal-length episodes (no padding compute; needed by trainer.tbptt_steps)
    bucket_by_length: bool = False
    # > 0: every model's input frame minus the mean training frame, times this gain
    # (dava_core.models.frame); 0: frames as they are, in [0, 1]
    frame_gain: float = 0.0
    # the target range of the per-joint min-max scaling of joints and commands
    joint_range: tuple[float, float] = (0.1, 0.9)
    motion_repeat: MotionRepeat = field(default_factory=MotionRepeat)
    # k > 0: the pick half of every consecutive training episode (from its neutral frame after
    # the drag) also taken k times per epoch as an episode of its own, started afresh
    # (dava_core.data.datamodule.pick_after_drag_halves); 0: off
    pick_after_drag_copies: int = 0
    augment: AugmentConfig = field(default_factory=AugmentConfig)

    def __post_init__(self) -> None:
        if isinstance(self.augment, Mapping):
            self.augment = AugmentConfig(**self.augment)
        if isinstance(self.motion_repeat, Mapping):
            self.motion_repeat = MotionRepeat(**self.motion_repeat)
        if isinstance(self.batch_size, bool) or not int(self.batch_size) >= 1:
            raise ValueError(f"batch_size must be a whole number >= 1, got {self.batch_size!r}")
        if not self.num_workers >= 0:
            raise ValueError(f"num_workers must be >= 0, got {self.num_workers!r}")
        check_pick_after_drag_copies(self.pick_after_drag_copies)
        if not float(self.frame_gain) >= 0:
            raise ValueError(f"frame_gain must be >= 0 (0 = frames as they are), got "
                             f"{self.frame_gain!r}")
        lo, hi = (float(v) for v in self.joint_range)
        if not lo < hi:
            raise ValueError(f"joint_range must be [low, high] with low < high, got "
                             f"{list(self.joint_range)}")
        self.joint_range = (lo, hi)
        for key in ("image_height", "image_width"):
            if not int(getattr(self, key)) >= 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)!r}")

    @classmethod
    def coerce(cls, value: DataConfig | Mapping[str, Any] | Any) -> DataConfig:
        """A :class:`DataConfig` from itself, a dict of its fields or an OmegaConf node
        (``cfg.data``); raises ``ValueError`` naming the first bad key."""
        return typed_config(cls, value, "data")


C = TypeVar("C")


def typed_config(cls: type[C], value: C | Mapping[str, Any] | Any, section: str) -> C:
    """An instance of the config dataclass ``cls`` from itself, a dict of its fields or an
    OmegaConf node (resolved); unknown keys are a ``ValueError`` naming ``section``."""
    if isinstance(value, cls):
        return value
    d = plain_dict(value)
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(d) - set(names))
    if unknown:
        raise ValueError(f"unknown {section} key(s) {unknown}; valid: {', '.join(names)}")
    return cls(**d)


def plain_dict(value: Any) -> dict[str, Any]:
    """A plain dict of a mapping or an OmegaConf node (resolved)."""
    if isinstance(value, DictConfig):
        value = OmegaConf.to_container(value, resolve=True)
    if not isinstance(value, Mapping):
        raise TypeError(f"expected a mapping of config keys, got {type(value).__name__}")
    return dict(value)
