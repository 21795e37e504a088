"""What one training epoch of the `quick` recipe costs, and what each data lever adds to it.
Prints figures; asserts nothing.

Per setting (the recipe as `dava-train experiment=quick model=<model>` composes it, then the
recipe with one lever taken back), on data/quick.h5 (`make collect`):
  * batches and recurrent steps per epoch (sum over batches of B x T, tail hold included);
  * seconds of one training epoch (forward + backward + Adam, bf16 autocast as the recipe
    sets it, no validation, no probes), with the given torch threads.

Usage: .venv/bin/python benchmarks/bench_epoch.py [--model active_layered] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import torch
from dava_core.data.datamodule import DemoDataModule
from dava_core.experiments.config import module_kwargs
from dava_core.experiments.tune.trial_config import compose
from dava_core.training.train import fit_model

SETTINGS: dict[str, list[str]] = {
    "quick recipe": [],
    "  without tail hold": ["data.augment.tail_hold_steps=0"],
    "  picking x2 instead of x3": ["data.motion_repeat.picking=2"],
    "  without image hold": ["data.augment.image_hold=0"],
}


def data_kwargs(cfg) -> dict:
    return dict(batch_size=int(cfg.data.batch_size), augment=dict(cfg.data.augment),
                bucket_by_length=bool(cfg.data.bucket_by_length),
                motion_repeat={str(k): int(v) for k, v in dict(cfg.data.motion_repeat).items()})


def steps_per_epoch(cfg) -> tuple[int, int]:
    """(batches, sum of B x T over the batches) of one training epoch."""
    dm = DemoDataModule(cfg.data.path, **data_kwargs(cfg))
    dm.setup("fit")
    batches = [b["mask"].shape for b in dm.train_dataloader()]
    return len(batches), sum(b * t for b, t in batches)


def epoch_seconds(cfg, out: Path) -> float:
    model, loss = module_kwargs(cfg.model)
    t = cfg.trainer
    start = time.perf_counter()
    fit_model(cfg.model.name, cfg.data.path, out, 1, int(cfg.seed), model=model, loss=loss,
              lr=float(t.lr), lr_schedule=str(t.lr_schedule), lr_min_ratio=float(t.lr_min_ratio),
              gradient_clip_val=t.gradient_clip_val, val_every_n_epochs=2,
              accelerator="cpu", progress_bar=False,
              trainer_kwargs={"precision": str(t.precision), "limit_val_batches": 0,
                              "enable_checkpointing": True},
              **data_kwargs(cfg))
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="active_layered")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (the table runs two jobs of 1 thread on 2 cores)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{args.model}, quick preset, {args.threads} torch thread(s), one epoch each")
    print(f"{'setting':28s} {'batches':>7s} {'B x T':>7s} {'s/epoch':>8s}")
    for name, overrides in SETTINGS.items():
        with tempfile.TemporaryDirectory() as tmp:
            cfg = compose(["experiment=quick", f"model={args.model}", *overrides], Path(tmp))
            if not Path(cfg.data.path).exists():
                sys.exit(f"bench_epoch: no dataset at {cfg.data.path}; run `make collect` first")
            batches, steps = steps_per_epoch(cfg)
            seconds = epoch_seconds(cfg, Path(tmp))
        print(f"{name:28s} {batches:7d} {steps:7d} {seconds:8.1f}")


if __name__ == "__main__":
    main()
