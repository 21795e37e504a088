"""Truncated back-propagation through time: each training batch cut into windows of time.

A batch of 5 demonstrations x 132 steps is one optimiser update when trained whole. Cut into
windows of ``steps`` (44: three windows), it is three updates, each over a third of the frames,
and the recurrent state runs on from one window into the next (the module carries it,
detached: :meth:`dava_core.models.lightning_module.SequenceLightningModule.training_step`), so
every window starts from the state its sequence has reached, not from zero. Gradients reach
back at most ``steps`` steps. The augmentation (joint dropout, image hold, tail hold) is drawn
once per whole batch, before the cut, so the windows of a sequence agree with each other.

Each window is the batch's dict with every per-step tensor (``(B, T, ...)``, T the mask's
length, in dim 1) sliced to ``(B, t1 - t0, ...)`` and the rest (``length``) as it is, plus two
plain ints: ``window`` (0 for the first window of a batch, which starts from the initial state)
and ``window_batch`` (a counter of whole batches, so the module can check that the state it
carries belongs to this batch).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

from torch import Tensor


def check_tbptt(steps: object, bucketed: bool, key: str = "tbptt_steps",
                bucket_key: str = "bucket_by_length") -> None:
    """The one check of a truncated-BPTT setting (the data module's, and the Hydra config's
    with its keys' names): 0, or a whole number of steps >= 2 on equal-length batches."""
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0 or steps == 1:
        raise ValueError(f"{key} must be a whole number of steps >= 2, or 0 for whole "
                         f"sequences, got {steps!r}")
    if steps and not bucketed:
        raise ValueError(f"{key} > 0 needs {bucket_key}=true (windows of a padded batch would "
                         "carry the state of its padding)")


def window_bounds(length: int, steps: int) -> list[tuple[int, int]]:
    """``[(t0, t1), ...]`` covering ``range(length)`` in windows of ``steps`` (the last one
    shorter). A last window of a single step has no next-step pair, so it joins the one
    before it."""
    if steps < 2:  # a window needs a next-step pair (the attention and image losses)
        raise ValueError(f"window steps must be >= 2, got {steps}")
    bounds = [(t0, min(t0 + steps, length)) for t0 in range(0, length, steps)]
    if len(bounds) > 1 and bounds[-1][1] - bounds[-1][0] < 2:
        (a, _), (_, b) = bounds[-2], bounds[-1]
        bounds[-2:] = [(a, b)]
    return bounds


def split_windows(batch: dict[str, Any], steps: int) -> list[dict[str, Any]]:
    """The windows of one collated batch, in time order (see the module docstring)."""
    length = int(batch["mask"].shape[1])
    windows = []
    for j, (t0, t1) in enumerate(window_bounds(length, steps)):
        w = {k: (v[:, t0:t1] if _per_step(v, length) else v) for k, v in batch.items()}
        if not bool(w["mask"].any()):  # padding only: nothing to learn, nothing to carry
            break
        w["window"] = j
        windows.append(w)
    return windows


def _per_step(value: Any, length: int) -> bool:
    return isinstance(value, Tensor) and value.dim() >= 2 and value.shape[1] == length


class WindowedLoader:
    """Iterates a training DataLoader's batches as their windows (``steps`` per window).

    ``lengths`` (the sampler's batch lengths, known before the epoch) gives ``len()``, the
    number of updates an epoch makes, which Lightning's progress and schedules read; None
    leaves the loader unsized.
    """

    def __init__(self, loader: Iterable[dict[str, Tensor]], steps: int,
                 lengths: Iterable[int] | None = None) -> None:
        check_tbptt(steps, bucketed=True)
        if not steps:
            raise ValueError("a WindowedLoader needs tbptt steps >= 2 (0: use the loader itself)")
        self.loader, self.steps = loader, int(steps)
        self._len = (None if lengths is None else
                     sum(len(window_bounds(int(n), self.steps)) for n in lengths))
        self._batches = 0

    def __iter__(self) -> Iterator[dict[str, Any]]:
        for batch in self.loader:
            self._batches += 1
            for w in split_windows(batch, self.steps):
                w["window_batch"] = self._batches
                yield w

    def __len__(self) -> int:
        if self._len is None:
            raise TypeError("this WindowedLoader was built without batch lengths")
        return self._len
