"""Where do the attention heads look? Per-head image distance to the scene's moving parts.

The simulator projects the gripper tip, the object and the tool's blade and handle into the
camera image at every step (the dataset's ``privileged/*_uv``, x = column, y = row, in [0, 1],
the attention coordinates' convention). For a trained model, run teacher-forced over dataset
episodes and, per head and target, take the median distance between the head's coordinate and
the target and the share of steps within ``radius``. A head whose closest target is far (the
``none`` case) looks at something static: the background, a corner, the robot's base; such a
model cannot see where the bottle is, whatever its joint loss.

This is the cheap check of a training recipe: after a few dozen epochs it says whether the heads
are on the scene, long before the closed-loop success rate can. :class:`AttentionProbeCallback`
logs it during training (``eval.attention_probe_every_n_epochs``), at step = epoch::

    attention/object_r2      R^2 of the bottle's image position at the first frame from the
                             heads' coordinates (0: the attention cannot tell where it is)
    attention/tool_r2        the same for the tool blade
    attention/heads_on_scene heads whose median distance to some target is within 0.1
    attention/peak           mean heatmap maximum (1: one-hot on one cell, 1/P: uniform)

The callback also logs ``choice/onset_r2`` (:mod:`dava_core.analysis.motion_choice`): whether
the first commands follow the layout at all, and ``precision/*_tip_cm``
(:mod:`dava_core.analysis.grasp_precision`, on the validation episodes): how far from the
demonstrated gripper position the predicted commands would put the gripper, at the grasps. Those
need no attention, so they are logged for every model, Vanilla FCN included.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import lightning as L
import numpy as np
import torch
from dava_sim.dataset import Episode

from dava_core.analysis.grasp_precision import precision_metrics
from dava_core.analysis.motion_choice import ONSET_METRIC, onset_r2
from dava_core.analysis.probe_names import OBJECT_R2, PROBE_PREFIX
from dava_core.analysis.teacher_forcing import teacher_forced
from dava_core.data.datamodule import UV_TARGETS
from dava_core.training.restart import RestartCheck

TARGETS = UV_TARGETS  # the parts the simulator projects into every frame


class NoAttentionError(ValueError):
    """The model returns no attention coordinates (``coords``)."""


@dataclass(frozen=True)
class HeadTargets:
    """Per head: median distance to each target ``(N, K)`` and share within ``radius``."""

    targets: tuple[str, ...]
    median_distance: np.ndarray  # (N, K) image units ([0, 1] = the image width)
    share_within: np.ndarray  # (N, K) in [0, 1]
    radius: float
    spread: float  # mean pairwise distance between heads' mean coordinates
    peak: np.ndarray | None = None  # (N,) mean heatmap maximum (1 = one cell; 1/P = uniform)

    def closest(self) -> list[str]:
        """Per head, the target with the smallest median distance, or 'none' beyond radius."""
        out = []
        for row in self.median_distance:
            k = int(np.argmin(row))
            out.append(self.targets[k] if row[k] <= self.radius else "none")
        return out

    def on_scene(self) -> int:
        """How many heads have a target within ``radius`` (median)."""
        return sum(c != "none" for c in self.closest())

    def summary(self) -> str:
        parts = [f"h{n}:{c}({self.median_distance[n].min():.3f})"
                 for n, c in enumerate(self.closest())]
        peak = "" if self.peak is None else \
            ", peak " + "/".join(f"{p:.2f}" for p in self.peak)
        return f"{self.on_scene()}/{len(parts)} on scene, spread {self.spread:.2f}{peak}; " + \
            " ".join(parts)


@torch.no_grad()
def teacher_forced_attention(module: torch.nn.Module, episodes: Sequence[Episode]
                             ) -> tuple[list[np.ndarray], np.ndarray | None]:
    """Each episode's attention coordinates ``(T, N, 2)`` from a teacher-forced pass, and the
    heads' mean heatmap maximum ``(N,)`` (None for a model without heatmaps).

    ``module``: a trained :class:`~dava_core.models.lightning_module.SequenceLightningModule` whose
    model returns ``coords`` (the attention family; FCN Attention's keypoints).
    """
    out, peaks = [], []
    for ep in episodes:
        res = teacher_forced(module, ep.image, ep.joint)
        if "coords" not in res:
            raise NoAttentionError(f"model {type(module.model).__name__} returns no attention "
                                   "coordinates ('coords')")
        out.append(res["coords"].float().cpu().numpy())
        if "heatmaps" in res:
            peaks.append(res["heatmaps"].float().flatten(2).amax(-1).cpu().numpy())
    peak = np.concatenate(peaks, 0).mean(0) if peaks else None
    return out, peak


def head_targets(coords: Sequence[np.ndarray], episodes: Sequence[Episode],
                 targets: Sequence[str] = TARGETS, radius: float = 0.1,
                 peak: np.ndarray | None = None) -> HeadTargets:
    """Distances between heads ``coords[e] (T, N, 2)`` and the episodes' ``<target>_uv``."""
    if len(coords) != len(episodes) or not episodes:
        raise ValueError(f"need one coordinate array per episode, got {len(coords)} for "
                         f"{len(episodes)} episodes")
    dists: list[np.ndarray] = []  # per episode (T, N, K)
    for c, ep in zip(coords, episodes, strict=True):
        missing = [t for t in targets if f"{t}_uv" not in ep.privileged]
        if missing:
            raise ValueError(f"episode {ep.name!r} has no privileged {missing} projections; "
                             "re-collect the dataset with `dava-collect`")
        uv = np.stack([ep.privileged[f"{t}_uv"] for t in targets], 1)  # (T, K, 2)
        dists.append(np.linalg.norm(c[:, :, None, :] - uv[:, None, :, :], axis=-1))
    d = np.concatenate(dists, 0)  # (sum T, N, K)
    mean_xy = np.concatenate(coords, 0).mean(0)  # (N, 2)
    n = mean_xy.shape[0]
    pair = [np.linalg.norm(mean_xy[i] - mean_xy[j]) for i in range(n) for j in range(i + 1, n)]
    return HeadTargets(tuple(targets), np.median(d, 0), (d <= radius).mean(0), float(radius),
                       float(np.mean(pair)) if pair else 0.0, peak)


def position_r2(coords: Sequence[np.ndarray], episodes: Sequence[Episode],
                target: str = "object", step: int = 0) -> np.ndarray:
    """R^2 ``(2,)`` of the least-squares fit from all heads' coordinates at ``step`` to the
    target's image position at that step, across episodes.

    The question the task asks of vision at the first frame is "where is the bottle?"; with
    R^2 near 0 the attention carries no answer (every head looks at the same place whatever
    the layout) and no predictor can choose between picking and dragging.
    """
    if len(coords) != len(episodes) or len(episodes) < 3:
        raise ValueError(f"need >= 3 episodes with one coordinate array each, got "
                         f"{len(coords)} arrays for {len(episodes)} episodes")
    x = np.stack([c[step].reshape(-1) for c in coords])  # (E, 2N)
    y = np.stack([ep.privileged[f"{target}_uv"][step] for ep in episodes])  # (E, 2)
    xb = np.c_[x, np.ones(len(x))]
    w, *_ = np.linalg.lstsq(xb, y, rcond=None)
    ss_res = ((xb @ w - y) ** 2).sum(0)
    ss_tot = ((y - y.mean(0)) ** 2).sum(0)
    # a target that never moves across episodes has nothing to explain: 0
    return np.where(ss_tot > 1e-12, 1.0 - ss_res / np.maximum(ss_tot, 1e-12), 0.0)


def available_targets(episodes: Sequence[Episode]) -> tuple[str, ...]:
    """The :data:`TARGETS` whose projections every episode carries."""
    return tuple(t for t in TARGETS if all(f"{t}_uv" in ep.privileged for ep in episodes))


def probe_metrics(module: torch.nn.Module, episodes: Sequence[Episode]) -> dict[str, float]:
    """The ``attention/*`` metrics of ``module`` on ``episodes`` (see the module docstring);
    only for the targets the episodes carry."""
    targets = available_targets(episodes)
    if not targets:
        raise ValueError("the episodes carry no privileged *_uv projections to probe against")
    coords, peak = teacher_forced_attention(module, episodes)
    ht = head_targets(coords, episodes, targets=targets, peak=peak)
    out = {f"{PROBE_PREFIX}/heads_on_scene": float(ht.on_scene())}
    for name, target in (("object_r2", "object"), ("tool_r2", "tool_blade")):
        if target in targets:
            out[f"{PROBE_PREFIX}/{name}"] = float(position_r2(coords, episodes, target).mean())
    if peak is not None:
        out[f"{PROBE_PREFIX}/peak"] = float(peak.mean())
    return out


def _thinned(episodes: list[Episode], at_most: int) -> list[Episode]:
    """Every k-th episode, k the smallest step that keeps at most ``at_most`` of them."""
    return episodes[:: max(1, -(-len(episodes) // at_most))]


def probe_episodes(data: Any, max_episodes: int = 48) -> list[Episode]:
    """The episodes the probes run on: the dataset's (``read_dataset``'s result) training and
    validation episodes, thinned to at most ``max_episodes``."""
    return _thinned([ep for split in ("train", "val") for ep in data.splits.get(split, [])],
                    max_episodes)


class AttentionProbeCallback(L.Callback):
    """Every ``every_n_epochs`` epochs (and after the last) log :func:`probe_metrics` and
    ``choice/onset_r2`` on the dataset's episodes (train and val), and the grasp-precision probe
    on its validation episodes (the training ones when it has none). A model without attention
    coordinates gets the onset and precision probes only."""

    def __init__(self, data_path: str, every_n_epochs: int, max_episodes: int = 48) -> None:
        if every_n_epochs < 1:
            raise ValueError(f"every_n_epochs must be >= 1, got {every_n_epochs}")
        from dava_sim.dataset import read_dataset

        data = read_dataset(data_path)
        self.episodes = probe_episodes(data, max_episodes)
        # untrained layouts say whether the fit generalises to where the bottle was not
        self.precision_episodes = _thinned(
            data.splits.get("val", []) or data.splits.get("train", []), max_episodes)
        self.every = int(every_n_epochs)
        self.history: list[dict[str, float]] = []
        # an R^2 needs a few layouts; a dataset without projections has nothing to probe
        self.attention = len(self.episodes) >= 3 and bool(available_targets(self.episodes))
        self.onset = len({ep.motion for ep in self.episodes}) >= 2

    @property
    def enabled(self) -> bool:
        return self.attention or self.onset or bool(self.precision_episodes)

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: torch.nn.Module) -> None:
        done = trainer.current_epoch + 1
        if trainer.sanity_checking or not (done % self.every == 0
                                           or done >= (trainer.max_epochs or 0)):
            return
        if not self.enabled:
            return
        was_training = pl_module.training
        metrics: dict[str, float] = {}
        try:
            with torch.autocast(pl_module.device.type, enabled=False):
                if self.attention:
                    try:
                        metrics.update(probe_metrics(pl_module, self.episodes))
                    except NoAttentionError:  # Vanilla FCN: no heads to probe
                        self.attention = False
                if self.onset:
                    try:
                        metrics[ONSET_METRIC] = onset_r2(pl_module, self.episodes)
                    except ValueError as exc:  # e.g. every start identical: nothing to probe
                        warnings.warn(f"onset probe off: {exc}", stacklevel=1)
                        self.onset = False
                if self.precision_episodes:
                    metrics.update(precision_metrics(pl_module, self.precision_episodes))
        finally:
            pl_module.train(was_training)
        if not metrics:
            return
        epoch = trainer.current_epoch
        self.history.append({"epoch": float(epoch), **metrics})
        for logger in trainer.loggers:
            logger.log_metrics({**metrics, "epoch": float(epoch)}, step=epoch)


class ObjectFoundCheck(RestartCheck):
    """The restart check of ``trainer.restart_check_epoch`` (:mod:`dava_core.training.restart`):
    after ``epoch`` epochs, ``attention/object_r2`` (:func:`probe_metrics`) on ``episodes``
    (:func:`probe_episodes` of the training dataset ``source``; no evaluation layout), against
    ``min_r2``. A model without attention coordinates passes (nothing to check; a warning says
    so). :meth:`factory` reads the dataset once for every attempt's check."""

    name = OBJECT_R2

    def __init__(self, episodes: Sequence[Episode], epoch: int, min_r2: float,
                 source: str = "the dataset") -> None:
        super().__init__(epoch, min_r2)
        if len(episodes) < 3 or "object" not in available_targets(episodes):
            raise ValueError(f"{source}: the restart check needs >= 3 episodes with the "
                             "privileged object projections (re-collect with `dava-collect`), "
                             "or set trainer.restart_check_epoch=0")
        self.episodes = list(episodes)

    @classmethod
    def factory(cls, data_path: str, epoch: int, min_r2: float, max_episodes: int = 48
                ) -> Callable[[], ObjectFoundCheck]:
        """A new check per call (one per attempt of a fit) on the dataset at ``data_path``,
        read here, once."""
        from dava_sim.dataset import read_dataset

        episodes = probe_episodes(read_dataset(data_path), max_episodes)
        return lambda: cls(episodes, epoch, min_r2, source=data_path)

    def measure(self, pl_module: L.LightningModule) -> float | None:
        try:
            return probe_metrics(pl_module, self.episodes).get(OBJECT_R2)
        except NoAttentionError:
            warnings.warn(f"{type(pl_module.model).__name__} has no attention coordinates: the "
                          "restart check passes it", stacklevel=1)
            return None
