"""The blob check: can a model read *where* something is in the image, in seconds?

The task needs exactly this ability (where is the bottle, where is the tool), and a model
that cannot find one bright blob on a dark image cannot find a bottle on a table. The check
trains a registered model for 200 Adam steps on synthetic sequences: 64x64 frames,
one bright square of ``blob`` pixels at a random place per sequence (static over the ``T``
steps), a 2-"joint" target equal to the blob centre in image units ``(x=col, y=row)`` in
[0, 1]; the input joints carry no information (a constant 0.5). Reported, on fresh batches:

    pos_err    mean |predicted - true| position (image units; predicting the mean: ~0.2)
    head_dist  per sequence the distance of the closest attention head to the blob,
               averaged (models with attention: their ``coords`` output); None otherwise
    heads_spread  mean distance between the heads' coordinates (0: identical heads)

``tests/core/test_learnability.py`` and ``tests/baselines/test_learnability.py`` require it of
every model before anything trains for half an hour; ``benchmarks/bench_learnability.py``
prints the figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from dava_core.models.registry import build_module


@dataclass(frozen=True)
class BlobReport:
    pos_err: float
    head_dist: float | None
    heads_spread: float | None
    steps: int


def blob_batch(gen: torch.Generator, batch: int = 16, t: int = 8, size: int = 64,
               blob: int = 4) -> dict[str, Tensor]:
    """A training batch in the data module's format: ``image (B,T,3,H,W)`` in [0, 1],
    ``joint``/``joint_in`` constant 0.5, ``target (B,T,2)`` = blob centre, ``mask`` all True."""
    lo = blob / 2 / size
    pos = lo + torch.rand(batch, 2, generator=gen) * (1 - 2 * lo)  # centre, in [0, 1]
    image = torch.full((batch, t, 3, size, size), 0.1)
    image += 0.02 * torch.randn(image.shape, generator=gen)  # a little texture everywhere
    for b in range(batch):
        c0 = int(round(float(pos[b, 0]) * size - blob / 2))
        r0 = int(round(float(pos[b, 1]) * size - blob / 2))
        image[b, :, 0, r0:r0 + blob, c0:c0 + blob] = 0.95
        image[b, :, 1, r0:r0 + blob, c0:c0 + blob] = 0.85
        image[b, :, 2, r0:r0 + blob, c0:c0 + blob] = 0.3
        # the true centre of the drawn pixels
        pos[b, 0] = (c0 + blob / 2) / size
        pos[b, 1] = (r0 + blob / 2) / size
    target = pos[:, None, :].expand(batch, t, 2).contiguous()
    joint = torch.full((batch, t, 2), 0.5)
    mask = torch.ones(batch, t, dtype=torch.bool)
    return {"image": image.clamp(0, 1), "joint": joint, "joint_in": joint, "target": target,
            "mask": mask, "neutral": torch.zeros_like(mask),
            "length": torch.full((batch,), t, dtype=torch.int64)}


def _position_errors(out: dict[str, Tensor], target: Tensor, t: int
                     ) -> tuple[Tensor, Tensor | None]:
    """Over the last half of ``t`` steps (the model has seen the frame a few times): mean
    |predicted - true| position, and the closest head's mean distance to the target (None for
    a model without ``coords``). ``target`` (B, T, 2) in image units."""
    k = max(1, t // 2)
    err = (out["joint"][:, -k:] - target[:, -k:]).abs().mean()
    if "coords" not in out:
        return err, None
    c = out["coords"][:, -k:]  # (B, k, N, 2)
    return err, (c - target[:, -k:, None, :]).norm(dim=-1).min(-1).values.mean()


def _evaluate(module: Any, gen: torch.Generator, blob: int, batch: int, t: int,
              batches: int = 2, size: int = 64) -> tuple[float, float | None, float | None]:
    errs, dists, spreads = [], [], []
    module.eval()
    with torch.no_grad():
        for _ in range(batches):
            b = blob_batch(gen, batch=batch, t=t, size=size, blob=blob)
            out = module.model(b["image"], b["joint_in"])
            # the last half of the steps: the model has seen the frame a few times
            err, dist = _position_errors(out, b["target"], t)
            errs.append(err)
            if dist is not None:
                dists.append(dist)
            k = max(1, t // 2)
            if "coords" in out:
                c = out["coords"][:, -k:]  # (B, k, N, 2)
                n = c.shape[-2]
                pair = (c[..., :, None, :] - c[..., None, :, :]).norm(dim=-1)
                spreads.append(pair.sum((-1, -2)).mean() / max(n * (n - 1), 1))
    module.train()
    mean = lambda xs: float(torch.stack(xs).mean()) if xs else None  # noqa: E731
    return float(torch.stack(errs).mean()), mean(dists), mean(spreads)


def blob_check(model_name: str, steps: int = 200, lr: float = 3e-3, blob: int = 4,
               seed: int = 0, batch: int = 8, t: int = 8, model: dict[str, Any] | None = None,
               loss: dict[str, Any] | None = None, size: int = 64) -> BlobReport:
    """Train ``model_name`` (registry name) on ``batch`` x ``t`` blob sequences of ``size`` x
    ``size`` frames for ``steps`` Adam steps, then measure on fresh sequences.

    ``t`` >= 8: the layered predictor reads the coordinates two steps late (eq. 5 feeds
    h_shared^t the modal states of t-1, and h_joint reads h_shared^{t-1}), so with 4 steps its
    readout has barely seen the blob (measured: heads on the blob, position still the mean).
    lr 3e-3: the training recipe's (docs/notebook/recipe-search.md)."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    module = build_module(model_name, joint_dim=2, model=model, loss=loss, lr=lr,
                          normalizer={"joint_min": [0.0, 0.0], "joint_max": [1.0, 1.0],
                                      "joint_range": [0.0, 1.0]}, image_size=[size, size])
    opt = torch.optim.Adam(module.parameters(), lr=lr)
    module.train()
    for _ in range(steps):
        losses = module.compute_losses(blob_batch(gen, batch=batch, t=t, size=size, blob=blob))
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
    err, dist, spread = _evaluate(module, torch.Generator().manual_seed(seed + 1), blob, batch,
                                  t, size=size)
    return BlobReport(err, dist, spread, steps)


# ---------------------------------------------------------------------- the task's own frames
@dataclass(frozen=True)
class TaskFrameReport:
    pos_err: float  # mean |predicted - true| bottle position on held-out frames (image units)
    mean_guess: float  # the same for the training frames' mean position
    head_dist: float | None  # closest head to the bottle, averaged over held-out frames
    steps: int


def task_frames(n_per_motion: int, seed: int, size: int = 64) -> tuple[Tensor, Tensor]:
    """First frames of ``n_per_motion`` seeded layouts per motion, rendered by the simulator:
    images uint8 ``(N, H, W, 3)`` and the bottle's image position ``(N, 2)`` in [0, 1]."""
    import numpy as np
    from dava_sim.env import ToolUseEnv
    from dava_sim.layouts import MOTIONS, sample_test_layouts

    images, uv = [], []
    env = None
    try:
        for motion in MOTIONS:
            for lay in sample_test_layouts(motion, n_per_motion, seed):
                if env is None:
                    env = ToolUseEnv(lay, image_size=(size, size))
                obs = env.reset(lay)
                images.append(obs.image.copy())
                uv.append(env.project(env.privileged()["object"][None])[0])
    finally:
        if env is not None:
            env.close()
    return (torch.from_numpy(np.stack(images)),
            torch.from_numpy(np.stack(uv).astype(np.float32)))


def task_frame_check(model_name: str, steps: int = 200, lr: float = 3e-3,
                     frame_gain: float = 0.0, seed: int = 0, batch: int = 8, t: int = 8,
                     n_train: int = 24, n_test: int = 10,
                     model: dict[str, Any] | None = None,
                     loss: dict[str, Any] | None = None, size: int = 64) -> TaskFrameReport:
    """The blob check on the task's own frames: train ``model_name`` to output the bottle's
    image position from the first frame of ``n_train`` layouts per motion (held over ``t``
    steps; input joints a constant 0.5) for ``steps`` Adam steps, then measure on ``n_test``
    other layouts per motion, frames rendered ``size`` pixels a side. Few distinct frames, a
    low-contrast bottle and the arm in view make it harder than the blob: the limit the
    training data sets, in seconds. ``frame_gain`` > 0 centres the frames on the training
    frames' mean (:mod:`dava_core.models.frame`)."""
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    train_img, train_uv = task_frames(n_train, seed=10_000 + seed, size=size)
    test_img, test_uv = task_frames(n_test, seed=20_000 + seed, size=size)
    image_size = list(train_img.shape[1:3])
    module = build_module(model_name, joint_dim=2, model=model, loss=loss, lr=lr,
                          normalizer={"joint_min": [0.0, 0.0], "joint_max": [1.0, 1.0],
                                      "joint_range": [0.0, 1.0]}, image_size=image_size,
                          frame_gain=frame_gain)
    if frame_gain > 0:
        module.fit_frame_mean(train_img.double().mean(0).div(255).permute(2, 0, 1).float())

    def sequences(img: Tensor, uv: Tensor) -> dict[str, Tensor]:
        b = len(img)
        frames = img.permute(0, 3, 1, 2).float().div(255)[:, None].expand(b, t, -1, -1, -1)
        joint = torch.full((b, t, 2), 0.5)
        mask = torch.ones(b, t, dtype=torch.bool)
        return {"image": frames, "joint": joint, "joint_in": joint,
                "target": uv[:, None].expand(b, t, 2).contiguous(), "mask": mask,
                "neutral": torch.zeros_like(mask), "length": torch.full((b,), t)}

    opt = torch.optim.Adam(module.parameters(), lr=lr)
    module.train()
    for _ in range(steps):
        idx = torch.randint(0, len(train_img), (batch,), generator=gen)
        losses = module.compute_losses(sequences(train_img[idx], train_uv[idx]))
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
    module.eval()
    with torch.no_grad():
        b = sequences(test_img, test_uv)
        out = module.model(b["image"], b["joint_in"])
    err_t, dist_t = _position_errors(out, b["target"], t)
    err = float(err_t)
    guess = float((test_uv - train_uv.mean(0)).abs().mean())
    dist = float(dist_t) if dist_t is not None else None
    return TaskFrameReport(err, guess, dist, steps)
