"""What one training epoch of the `quick` recipe costs, and what each data lever adds to it.
Prints figures; asserts nothing.

Per setting (the recipe as `dava-train experiment=quick model=<model>` composes it, then the
recipe with one lever taken back), on data/quick.h5 (`make collect`):
  * batches and recurrent steps per epoch (sum over batches of B x T, tail hold included);
  * seconds of one training epoch, timed inside Lightning's epoch (forward + backward + Adam,
    at the recipe's precision (fp32); no set-up, validation, success curve or probes),
    trained by the table's own `fit_from_config`, with the given torch threads.

Usage: .venv/bin/python benchmarks/bench_epoch.py [--model active_layered] [--threads 1]
           [--only "batch"]   # the settings whose name contains the text, and the recipe
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import lightning as L
import torch
from dava_core.experiments.app_logging import tidy_library_logging
from dava_core.experiments.pipeline import fit_from_config
from dava_core.experiments.tune.trial_config import compose

SETTINGS: dict[str, list[str]] = {
    "quick recipe": [],
    "  without tail hold": ["data.augment.tail_hold_steps=0"],
    "  picking x2 instead of x3": ["data.motion_repeat.picking=2"],
    "  without image hold": ["data.augment.image_hold=0"],
    # Larger batches: fewer updates per epoch, each on more sequences (issue 30's untried lever).
    "  batch 10 instead of 5": ["data.batch_size=10"],
    "  batch 20 instead of 5": ["data.batch_size=20"],
    # A quarter of the pixels: the same demonstrations rendered at 32x32
    # (data/quick32.h5, written by `make collect`).
    "  images 32x32 instead of 64": ["data.name=quick32", "data.image_height=32",
                                     "data.image_width=32"],
    "  images 32x32, strides 2,2,1": ["data.name=quick32", "data.image_height=32",
                                      "data.image_width=32", "model.strides=[2,2,1]"],
    # the preset that packs the above for every model (each at its own strides)
    "  preset quick32 (32x32)": ["experiment=quick32"],
}
# One epoch of training only: no validation epoch, success curve or probes.
ONE_EPOCH = ["trainer.max_epochs=1", "trainer.val_every_n_epochs=2",
             "eval.curve_every_n_epochs=0", "eval.attention_probe_every_n_epochs=0"]


class EpochTimer(L.Callback):
    """Wall-clock seconds of the training epoch itself (not set-up or the sanity check)."""

    def on_train_epoch_start(self, trainer, module) -> None:
        self.start = time.perf_counter()

    def on_train_epoch_end(self, trainer, module) -> None:
        self.seconds = time.perf_counter() - self.start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="active_layered")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (the table runs two jobs of 1 thread on 2 cores)")
    ap.add_argument("--only", default="",
                    help="run only the settings whose name contains this text (and the recipe)")
    args = ap.parse_args()
    settings = {name: o for name, o in SETTINGS.items()
                if not o or args.only.lower() in name.lower()}
    torch.set_num_threads(args.threads)
    tidy_library_logging()  # no cloud-logger advert or pytree warning between the rows
    print(f"{args.model}, quick preset, {args.threads} torch thread(s), one epoch each")
    print(f"{'setting':28s} {'batches':>7s} {'B x T':>7s} {'s/epoch':>8s} {'s/update':>8s}")
    for name, overrides in settings.items():
        with tempfile.TemporaryDirectory() as tmp:
            preset = [o for o in overrides if o.startswith("experiment=")] or ["experiment=quick"]
            rest = [o for o in overrides if not o.startswith("experiment=")]
            cfg = compose([*preset, f"model={args.model}", *ONE_EPOCH, *rest], Path(tmp))
            if not Path(cfg.data.path).exists():
                sys.exit(f"bench_epoch: no dataset at {cfg.data.path}; run `make collect` first"
                         " (it writes data/quick.h5 and the 32x32 rows' data/quick32.h5)")
            timer = EpochTimer()
            _, trainer = fit_from_config(cfg, Path(tmp), logger=False, callbacks=[timer])
            # the shapes the epoch trained on: the same collate, tail hold included
            shapes = [b["mask"].shape for b in trainer.datamodule.train_dataloader()]
        steps = sum(b * t for b, t in shapes)
        print(f"{name:28s} {len(shapes):7d} {steps:7d} {timer.seconds:8.1f} "
              f"{timer.seconds / len(shapes):8.3f}")


if __name__ == "__main__":
    main()
