"""The shared data module: whole demonstration sequences, padded to the longest, with a mask.

A batch is a dict (B episodes, T = longest episode in the batch, J joints, H x W images)::

    image     float32 (B, T, 3, H, W)  in [0, 1] (augmented when training with augmentation)
    joint     float32 (B, T, J)        clean observed joints min-max scaled into ``joint_range``
    joint_in  float32 (B, T, J)        joints fed to the model (``joint`` + optional noise)
    target    float32 (B, T, J)        the command applied after frame t (the dataset's
                                       ``action``), scaled like ``joint``: what the model
                                       predicts at step t and the closed loop executes
    mask      bool    (B, T)           True on real steps, False on padding
    neutral   bool    (B, T)           True where the phase is "neutral" (optional state loss)
    length    int64   (B,)             real length of each episode
    target_uv float32 (B, T, K, 2)     where the scene's parts are in the frame shown at t
                                       (``UV_TARGETS``; the dataset's ``privileged/<k>_uv``,
                                       x = column, y = row, in [0, 1]); only for datasets that
                                       hold them (every ``dava-collect`` file). Privileged:
                                       read by the attention-target loss and the probes only

Padding repeats the last real step (the values never reach a loss: every loss is masked).
The dataset is small (36 episodes of 60-120 64x64 frames, ~40 MB as uint8) and is held in
memory as uint8; frames become float per batch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from dava_sim.dataset import Dataset, DatasetError, Episode, read_dataset
from dava_sim.expert import EPISODE_LENGTH
from dava_sim.layouts import MOTIONS
from torch import Tensor
from torch.utils.data import DataLoader, Sampler
from torch.utils.data import Dataset as TorchDataset

from dava_core.data.config import (
    AugmentConfig,
    DataConfig,
    check_motion_repeat,
    check_pick_after_drag_copies,
)
from dava_core.data.normalize import Normalizer
from dava_core.data.plans import mean_plans
from dava_core.data.windows import WindowedLoader, check_tbptt

# The scene parts the simulator projects into every frame (privileged/<name>_uv), in the
# order of the batch's ``target_uv`` axis K.
UV_TARGETS: tuple[str, ...] = ("gripper_tip", "object", "tool_blade", "tool_handle")
# A consecutive episode: the drag's frames 0..59, one neutral frame, then the pick.
PICK_HALF_START = EPISODE_LENGTH["dragging"]


def episode_uv(ep: Episode) -> np.ndarray | None:
    """``(T, K, 2)`` image positions of :data:`UV_TARGETS` in ``ep``, None when the episode
    lacks any of them (a dataset written without privileged projections)."""
    if not all(f"{k}_uv" in ep.privileged for k in UV_TARGETS):
        return None
    return np.stack([ep.privileged[f"{k}_uv"] for k in UV_TARGETS], 1).astype(np.float32)

NEUTRAL_PHASE = "neutral"


class EpisodeDataset(TorchDataset):
    """Episodes in memory as tensors: uint8 images, normalised float joints."""

    def __init__(self, episodes: Sequence[Episode], normalizer: Normalizer,
                 neutral_index: int | None) -> None:
        self.items: list[dict[str, Tensor]] = []
        with torch.no_grad():
            for ep in episodes:
                phase = torch.as_tensor(ep.phase.astype(np.int64))
                neutral = (phase == neutral_index) if neutral_index is not None else \
                    torch.zeros_like(phase, dtype=torch.bool)
                item = {
                    "image": torch.as_tensor(ep.image),  # uint8 (T, H, W, 3)
                    "joint": normalizer.normalize_joint(torch.as_tensor(ep.joint)),
                    "target": normalizer.normalize_joint(torch.as_tensor(ep.action)),
                    "neutral": neutral,
                    "motion": torch.tensor(MOTIONS.index(ep.motion)),  # index in MOTIONS
                }
                uv = episode_uv(ep)
                if uv is not None:
                    item["target_uv"] = torch.as_tensor(uv)  # (T, K, 2)
                self.items.append(item)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict[str, Tensor]:
        return self.items[i]


def _pad_to(x: Tensor, t: int) -> Tensor:
    """Pad dim 0 to length ``t`` by repeating the last element."""
    if x.shape[0] == t:
        return x
    return torch.cat([x, x[-1:].expand(t - x.shape[0], *x.shape[1:])], dim=0)


class Collate:
    """Pads a list of episodes into a batch; applies augmentation if given (training only)."""

    def __init__(self, augment: AugmentConfig | None = None) -> None:
        self.augment = augment if augment is not None and augment.enabled else None

    def __call__(self, items: list[dict[str, Tensor]]) -> dict[str, Tensor]:
        lengths = torch.tensor([it["joint"].shape[0] for it in items], dtype=torch.int64)
        t = int(lengths.max())
        # uint8 (B, T, 3, H, W) until the augmentation's frame moves (tail and image hold) are
        # done: they only copy frames, and copying bytes costs a quarter of copying floats.
        image = torch.stack([_pad_to(it["image"], t) for it in items]).movedim(-1, -3)
        joint = torch.stack([_pad_to(it["joint"], t) for it in items])
        target = torch.stack([_pad_to(it["target"], t) for it in items])
        neutral = torch.stack([_pad_to(it["neutral"], t) for it in items])
        mask = torch.arange(t)[None, :] < lengths[:, None]
        batch = {"image": image, "joint": joint, "joint_in": joint, "target": target,
                 "mask": mask, "neutral": neutral & mask, "length": lengths}
        if all("motion" in it for it in items):  # EpisodeDataset's items have it
            batch["motion"] = torch.stack([it["motion"] for it in items])
        if all("target_uv" in it for it in items):
            batch["target_uv"] = torch.stack([_pad_to(it["target_uv"], t) for it in items])
        if self.augment is not None:
            return augment_batch(batch, self.augment)
        return dict(batch, image=_to_unit(image))


def _to_unit(image: Tensor) -> Tensor:
    """uint8 frames -> float32 in [0, 1] (float frames are returned as they are)."""
    return Normalizer.image_to_unit(image) if image.dtype == torch.uint8 else image


def augment_batch(batch: dict[str, Tensor], cfg: AugmentConfig,
                  generator: torch.Generator | None = None) -> dict[str, Tensor]:
    """Tail hold on every time-major key; image hold, colour jitter + noise on ``image``; joint
    hold and noise on ``joint_in``; ``joint`` and ``target`` are untouched. ``image`` (B, T, 3,
    H, W) is uint8 (0..255) or float in [0, 1]; the result's is float32 in [0, 1]. The input
    batch is not modified."""
    given = batch["image"]
    if cfg.tail_hold_steps > 0:
        held = None
        if cfg.tail_hold_skip:
            if "motion" not in batch:
                raise KeyError("augment.tail_hold_skip needs each sequence's motion (batch key "
                               "'motion', as EpisodeDataset's items carry it)")
            skip = torch.tensor([MOTIONS.index(m) for m in cfg.tail_hold_skip],
                                dtype=torch.int64)
            held = ~torch.isin(batch["motion"], skip)
        batch = extend_at_rest(batch, cfg.tail_hold_steps, held=held)
    image = batch["image"]
    b = image.shape[0]
    shape = (b, 1, 1, 1, 1)
    out = dict(batch)
    if cfg.image_hold > 0:
        src = hold_source(batch["neutral"], batch["mask"], cfg, generator)
        image = gather_steps(image, src)
        if "target_uv" in batch:  # where the parts are in the frame each step now shows
            out["target_uv"] = gather_steps(batch["target_uv"], src)
    # The jitter below works in place (one 32 MB buffer per batch instead of one per operation:
    # the allocations were most of the collate's time) on a tensor this function owns.
    image = _to_unit(image)
    if image is given:  # float frames neither moved nor converted: the caller's, work on a copy
        image = image.clone()
    if cfg.contrast > 0:
        mean = image.mean(dim=(1, 2, 3, 4), keepdim=True)
        factor = 1 + (torch.rand(shape, generator=generator) * 2 - 1) * cfg.contrast
        image.sub_(mean).mul_(factor).add_(mean)
    if cfg.brightness > 0:
        image.add_((torch.rand(shape, generator=generator) * 2 - 1) * cfg.brightness)
    if cfg.image_noise > 0:
        image.add_(torch.randn(image.shape, generator=generator).mul_(cfg.image_noise))
    out["image"] = image.clamp_(0.0, 1.0)
    joint_in = batch["joint"]
    if cfg.joint_dropout > 0:
        drop = torch.rand(b, generator=generator) < cfg.joint_dropout  # (B,)
        held = joint_in[:, :1].expand_as(joint_in)
        hold = drop[:, None].expand(b, joint_in.shape[1])  # (B, T)
        if cfg.joint_hold_steps > 0:
            span = torch.randint(1, cfg.joint_hold_steps + 1, (b,), generator=generator)
            hold = hold & (torch.arange(joint_in.shape[1])[None, :] < span[:, None])
        joint_in = torch.where(hold[..., None], held, joint_in)
    if cfg.joint_noise > 0:
        noise = torch.randn(batch["joint"].shape, generator=generator) * cfg.joint_noise
        joint_in = joint_in + noise
    out["joint_in"] = joint_in
    return out


TIME_KEYS = ("image", "joint", "joint_in", "target", "neutral", "target_uv")


def extend_at_rest(batch: dict[str, Tensor], steps: int, held: Tensor | None = None
                   ) -> dict[str, Tensor]:
    """Every sequence of ``batch`` (time-major keys (B, T, ...), ``mask`` (B, T), ``length``
    (B,)) continued for ``steps`` more steps by repeating its last valid frame; T grows by
    ``steps``, and the mask and lengths with it. ``held`` (B,) bool: only those sequences
    count their extra steps (the others' are padding, masked out; default all)."""
    length = batch["length"]
    t = batch["mask"].shape[1] + steps
    src = torch.minimum(torch.arange(t)[None, :], (length - 1)[:, None])  # (B, T')
    out = dict(batch)
    for key in (k for k in TIME_KEYS if k in batch):
        out[key] = gather_steps(batch[key], src)
    out["length"] = length + (steps if held is None else steps * held.to(length.dtype))
    out["mask"] = torch.arange(t)[None, :] < out["length"][:, None]
    out["neutral"] = out["neutral"] & out["mask"]
    return out


def later_anchors(neutral: Tensor, mask: Tensor) -> list[int]:
    """Neutral frames followed by a valid non-neutral one, after the first frame: where a later
    motion starts from (neutral, mask: (T,) bool)."""
    starts = neutral[:-1] & ~neutral[1:] & mask[1:]
    return [int(t) for t in torch.nonzero(starts).flatten() if int(t) > 0]


def hold_images(image: Tensor, neutral: Tensor, mask: Tensor, cfg: AugmentConfig,
                generator: torch.Generator | None = None) -> Tensor:
    """``image`` (B, T, 3, H, W) with, in each sequence drawn (probability ``cfg.image_hold``),
    its first frame repeated over its first 1..``image_hold_steps`` steps, and with
    ``image_hold_at="stages"`` each later start's neutral frame likewise over its own span
    (:class:`AugmentConfig`)."""
    return gather_steps(image, hold_source(neutral, mask, cfg, generator))


def gather_steps(x: Tensor, src: Tensor) -> Tensor:
    """``x`` (B, T, ...) with step t of row b taken from step ``src[b, t]``."""
    index = src.reshape(*src.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:])
    return torch.gather(x, 1, index)


def hold_source(neutral: Tensor, mask: Tensor, cfg: AugmentConfig,
                generator: torch.Generator | None = None) -> Tensor:
    """``(B, T)`` int64: the frame each step shows under :func:`hold_images`' draw (the
    identity where a sequence is not held)."""
    b, t = mask.shape
    held = torch.rand(b, generator=generator) < cfg.image_hold  # (B,)
    span = torch.randint(1, cfg.image_hold_steps + 1, (b,), generator=generator)
    src = torch.arange(t).repeat(b, 1)  # (B, T): the frame each step shows
    for i in torch.nonzero(held).flatten().tolist():
        src[i, :int(span[i])] = 0
        if cfg.image_hold_at == "stages":
            for a in later_anchors(neutral[i], mask[i]):
                j = int(torch.randint(1, cfg.image_hold_steps + 1, (1,), generator=generator))
                src[i, a:a + j] = a
    return src


class LengthBucketSampler(Sampler[list[int]]):
    """Batches of episodes of equal length, in a random order every epoch.

    A batch is padded to its longest episode, so a batch mixing 60-step picking and 120-step
    consecutive episodes computes 120 steps for every row. Grouping by length first computes
    each episode's own length: on the tool-use dataset (24 episodes of 60 steps, 12 of 120) an
    epoch runs ~30% fewer recurrent steps. Within a length, and across batches, the order is
    shuffled with torch's global generator (seeded by ``fit_model``).
    """

    def __init__(self, lengths: Sequence[int], batch_size: int, shuffle: bool = True) -> None:
        self.lengths = [int(v) for v in lengths]
        self.batch_size = int(batch_size)
        self.shuffle = shuffle

    def _batches(self) -> list[list[int]]:
        order = (torch.randperm(len(self.lengths)).tolist() if self.shuffle
                 else list(range(len(self.lengths))))
        groups: dict[int, list[int]] = {}
        for i in order:
            groups.setdefault(self.lengths[i], []).append(i)
        batches = [g[k:k + self.batch_size] for _, g in sorted(groups.items())
                   for k in range(0, len(g), self.batch_size)]
        if self.shuffle:
            batches = [batches[i] for i in torch.randperm(len(batches)).tolist()]
        return batches

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self._batches())

    def __len__(self) -> int:
        return len(self.batch_lengths())

    def batch_lengths(self) -> list[int]:
        """The episode length of each batch an epoch yields (in no particular order)."""
        counts: dict[int, int] = {}
        for n in self.lengths:
            counts[n] = counts.get(n, 0) + 1
        return [n for n, c in sorted(counts.items()) for _ in range(-(-c // self.batch_size))]


def repeat_motions(episodes: Sequence[Episode], repeat: Mapping[str, int]) -> list[Episode]:
    """``episodes`` with those of each motion in ``repeat`` taken ``repeat[motion]`` times (1 =
    once; motions not named once). Why: two of the three motions start by fetching the tool, so
    the start of picking is the minority choice; repeating its episodes balances what the model
    sees at the neutral pose without new demonstrations."""
    check_motion_repeat(repeat)
    return [ep for ep in episodes for _ in range(repeat.get(ep.motion, 1))]


def pick_after_drag_halves(episodes: Sequence[Episode], copies: int = 1) -> list[Episode]:
    """The pick half of every consecutive episode, ``copies`` times: its frames from the
    neutral frame that follows the drag (frame :data:`PICK_HALF_START`) to its end, as an
    episode of its own (``<name>/pick``; motion ``consecutive``, so the consecutive motion's
    augmentation choices apply). Why: the pick after a drag fails in closed loop, and a fresh
    pick in the scene a drag leaves (the tool lying beside the bottle) fails about as often
    (``dava-pick-after-drag``); only these halves show that scene, 24 of them against 72
    picking episodes per epoch. A half begins at the neutral pose, as every episode does."""
    check_pick_after_drag_copies(copies)
    out: list[Episode] = []
    for ep in episodes:
        if ep.motion != "consecutive" or copies == 0:
            continue
        s = PICK_HALF_START
        if ep.length <= s + 1:
            raise DatasetError(f"episode {ep.name!r}: a consecutive episode of {ep.length} "
                               f"frames has no pick after frame {s}; re-create the dataset "
                               "with `dava-collect`")
        half = Episode(motion=ep.motion, image=ep.image[s:], joint=ep.joint[s:],
                       action=ep.action[s:], phase=ep.phase[s:],
                       privileged={k: v[s:] for k, v in ep.privileged.items()},
                       layout=ep.layout, seed=ep.seed, success=ep.success,
                       name=f"{ep.name}/pick")
        out += [half] * copies
    return out


class DemoDataModule(L.LightningDataModule):
    """Train/val splits of one HDF5 dataset (``dava_sim.dataset`` schema).

    Args:
        path: the ``.h5`` file. A wrong schema version, a missing key or a corrupt file raises
            :class:`dava_sim.dataset.DatasetError` (a ``ValueError``) naming the file and the fix.
        batch_size: episodes per batch (paper: 5).
        joint_range: target range of the per-joint min-max scaling.
        augment: :class:`AugmentConfig` or a dict of its fields; off by default.
        num_workers: DataLoader workers (0: the data is in memory already).
        bucket_by_length: training batches hold episodes of one length
            (:class:`LengthBucketSampler`), so short episodes are not padded to long ones.
        motion_repeat: ``{motion: k}``, each training episode of that motion taken k times per
            epoch (:func:`repeat_motions`); the normalisation is fitted on the episodes once.
        pick_after_drag_copies: k > 0 adds the pick half of every consecutive training episode
            k times as an episode of its own (:func:`pick_after_drag_halves`).
        tbptt_steps: > 0 cuts every training batch into windows of this many steps, one
            optimiser update each, the recurrent state carried across
            (:mod:`dava_core.data.windows`); needs ``bucket_by_length``. 0: whole sequences.
            Validation always runs whole sequences.
    """

    def __init__(
        self,
        path: str | Path,
        batch_size: int = 5,
        joint_range: Sequence[float] = (0.1, 0.9),
        augment: AugmentConfig | dict[str, float] | None = None,
        num_workers: int = 0,
        shuffle: bool = True,
        bucket_by_length: bool = False,
        motion_repeat: Mapping[str, int] | None = None,
        tbptt_steps: int = 0,
        pick_after_drag_copies: int = 0,
    ) -> None:
        super().__init__()
        check_tbptt(tbptt_steps, bool(bucket_by_length))
        self.tbptt_steps = int(tbptt_steps)
        self.path = Path(path)
        self.batch_size = int(batch_size)
        self.joint_range = tuple(float(v) for v in joint_range)
        if isinstance(augment, dict):
            augment = AugmentConfig(**augment)
        self.augment = augment or AugmentConfig()
        self.num_workers = int(num_workers)
        self.shuffle = shuffle
        self.bucket_by_length = bool(bucket_by_length)
        self.motion_repeat = dict(motion_repeat or {})
        repeat_motions([], self.motion_repeat)  # bad names or counts fail here, before loading
        check_pick_after_drag_copies(pick_after_drag_copies)
        self.pick_after_drag_copies = int(pick_after_drag_copies)
        self.save_hyperparameters({
            "path": str(self.path), "batch_size": self.batch_size,
            "joint_range": list(self.joint_range), "augment": asdict(self.augment),
            "num_workers": self.num_workers, "bucket_by_length": self.bucket_by_length,
            "motion_repeat": self.motion_repeat, "tbptt_steps": self.tbptt_steps,
            "pick_after_drag_copies": self.pick_after_drag_copies,
        })
        self._data: Dataset | None = None
        self._normalizer: Normalizer | None = None
        self.train_set: EpisodeDataset | None = None
        self.val_set: EpisodeDataset | None = None


    @classmethod
    def from_config(cls, data: DataConfig | Mapping[str, Any], tbptt_steps: int = 0,
                    shuffle: bool = True) -> DemoDataModule:
        """The data module of a :class:`~dava_core.data.config.DataConfig` (or a dict / an
        OmegaConf node of its fields, e.g. the Hydra ``cfg.data``); ``tbptt_steps`` is the
        trainer's (``trainer.tbptt_steps``)."""
        c = DataConfig.coerce(data)
        return cls(c.path, batch_size=c.batch_size, joint_range=c.joint_range,
                   augment=c.augment, num_workers=c.num_workers, shuffle=shuffle,
                   bucket_by_length=c.bucket_by_length, motion_repeat=asdict(c.motion_repeat),
                   tbptt_steps=tbptt_steps, pick_after_drag_copies=c.pick_after_drag_copies)

    # ------------------------------------------------------------------ loading
    def setup(self, stage: str | None = None) -> None:
        if self._data is not None:
            return
        data = read_dataset(self.path)
        train = data.splits.get("train", [])
        if not train:
            raise DatasetError(f"dataset {self.path} has no training episodes; "
                               "re-create it with `dava-collect`")
        self._check_consistent(data)
        self._data = data
        # One scaling for observed joints and commands: the model reads the one and predicts
        # the other in the same units (the gripper command reaches 0 while holding the bottle,
        # where the observed opening never goes).
        self._normalizer = Normalizer.fit(
            np.concatenate([a for ep in train for a in (ep.joint, ep.action)]), self.joint_range)
        neutral = self.neutral_index
        self.train_set = EpisodeDataset(
            repeat_motions(train, self.motion_repeat)
            + pick_after_drag_halves(train, self.pick_after_drag_copies),
            self._normalizer, neutral)
        self.val_set = EpisodeDataset(data.splits.get("val", []), self._normalizer, neutral)

    def _check_consistent(self, data: Dataset) -> None:
        h, w = data.image_size
        j = data.joint_dim
        for eps in data.splits.values():
            for ep in eps:
                if ep.image.shape[1:3] != (h, w):
                    raise DatasetError(
                        f"dataset {self.path}, {ep.name}: image {ep.image.shape[1:3]} differs "
                        f"from the file's image_height/width {(h, w)}; re-run `dava-collect`")
                if ep.joint.shape[1] != j:
                    raise DatasetError(
                        f"dataset {self.path}, {ep.name}: {ep.joint.shape[1]} joints, other "
                        f"episodes have {j}; re-run `dava-collect`")
                if ep.length < 2:
                    raise DatasetError(f"dataset {self.path}, {ep.name}: needs >= 2 steps "
                                       "(a next-step target)")

    def _require(self) -> Dataset:
        if self._data is None:
            self.setup()
        assert self._data is not None
        return self._data

    # ------------------------------------------------------------------ properties
    @property
    def normalizer(self) -> Normalizer:
        """Statistics of the training split (calls :meth:`setup` if needed)."""
        self._require()
        assert self._normalizer is not None
        return self._normalizer

    @property
    def joint_dim(self) -> int:
        return self._require().joint_dim

    def mean_frame(self) -> torch.Tensor:
        """The mean of every frame of the training split (each episode once, however often
        ``motion_repeat`` takes it), float32 ``(3, H, W)`` in [0, 1]."""
        train = self._require().splits["train"]
        total = np.zeros((*self.image_size, 3), np.float64)
        count = 0
        for ep in train:
            total += ep.image.sum(axis=0, dtype=np.float64)
            count += len(ep.image)
        return torch.from_numpy((total / count / 255.0).astype(np.float32)).permute(2, 0, 1)

    def mean_plans(self) -> dict[str, Tensor]:
        """Each motion's mean training command sequence ``{motion: (T, J)}``, scaled like
        ``target`` (each episode once, however often ``motion_repeat`` takes it): what the
        blind reference replays and the plan prior starts from."""
        plans = mean_plans(self._require().splits["train"])
        return {m: self.normalizer.normalize_joint(torch.from_numpy(p)) for m, p in plans.items()}

    @property
    def image_size(self) -> tuple[int, int]:
        return self._require().image_size

    @property
    def phase_names(self) -> list[str]:
        return self._require().phase_names

    @property
    def neutral_index(self) -> int | None:
        names = self.phase_names
        return names.index(NEUTRAL_PHASE) if NEUTRAL_PHASE in names else None

    @property
    def attrs(self) -> dict[str, Any]:
        return self._require().attrs

    @property
    def has_uv_targets(self) -> bool:
        """Whether every training episode holds the part projections of :data:`UV_TARGETS`
        (what ``target_uv``, the attention-target loss and the probes read): read from the
        training items, which computed them once at :meth:`setup`."""
        self._require()
        assert self.train_set is not None
        return all("target_uv" in item for item in self.train_set.items)

    @property
    def has_val(self) -> bool:
        self._require()
        return self.val_set is not None and len(self.val_set) > 0

    # ------------------------------------------------------------------ loaders
    def train_dataloader(self) -> DataLoader | WindowedLoader:
        self._require()
        assert self.train_set is not None
        if self.bucket_by_length:
            lengths = [int(it["joint"].shape[0]) for it in self.train_set.items]
            sampler = LengthBucketSampler(lengths, self.batch_size, self.shuffle)
            loader = DataLoader(self.train_set, batch_sampler=sampler,
                                collate_fn=Collate(self.augment), num_workers=self.num_workers)
            if not self.tbptt_steps:
                return loader
            tail = self.augment.tail_hold_steps if self.augment.enabled else 0
            return WindowedLoader(loader, self.tbptt_steps,
                                  [n + tail for n in sampler.batch_lengths()])
        return DataLoader(self.train_set, batch_size=self.batch_size, shuffle=self.shuffle,
                          collate_fn=Collate(self.augment), num_workers=self.num_workers)

    def val_dataloader(self) -> DataLoader:
        self._require()
        return DataLoader(self.val_set, batch_size=self.batch_size, shuffle=False,
                          collate_fn=Collate(None), num_workers=self.num_workers)
