"""How far kernel-level work can speed up one training update: the update's floating-point
work against what this CPU computes per second at best. Prints figures; asserts nothing.

For each model, one update of the quick preset (batch 5 of equal-length training episodes,
64x64 frames, the table's own data module and module; forward + backward + Adam):

* **work**: floating-point operations per update, counted by ``torch.utils.flop_counter``
  (convolutions and matrix products, forward and backward; elementwise work is not counted, so
  the figure is a lower bound), split into convolutions and matrix products;
* **seconds**: the median of ``--repeats`` timed updates at ``--threads`` threads, in CPU
  seconds of this process (so other jobs on the machine barely change it; with several threads
  it is the threads' sum, and so is the peak's);
* **achieved**: work / seconds, in GFLOP/s;
* **peak**: the best of a large single-precision matrix product on the same threads (the rate
  oneDNN/MKL reach on this CPU; no real kernel does better on fp32);
* **bound**: seconds / (work / peak), the speed-up an update could gain if *every* counted
  operation ran at the peak and everything else (elementwise passes, copies, the Python loop
  over time steps) took no time at all. A lever that keeps the model, the batch and the frames
  per update cannot beat it; only less work (fewer or smaller frames, a smaller network, a
  lower precision the CPU computes natively) can.

Then, per conv layer of the proposed model's FCN (channels_last, as trained), forward and
forward + backward over the 660 frames of one update, each as GFLOP/s: where the gap to the
peak is.

Usage: .venv/bin/python benchmarks/bench_roofline.py [--models active_layered ...]
       [--threads 1] [--repeats 3]      (data/quick.h5 first: `make collect`)
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import torch
from dava_core.data.config import DataConfig, plain_dict
from dava_core.data.datamodule import DemoDataModule
from dava_core.experiments.tune.trial_config import compose
from dava_core.models.registry import build_module, split_model_keys, table_models
from dava_core.training.train import no_uninitialised_fill
from torch.utils.flop_counter import FlopCounterMode


def matmul_peak(threads: int, n: int = 2048, repeats: int = 5) -> float:
    """GFLOP/s of the best of ``repeats`` fp32 ``n x n`` matrix products."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b  # warm-up: thread pool, caches
    best = min(_seconds(lambda: a @ b) for _ in range(repeats))
    return 2 * n ** 3 / best / 1e9


def _seconds(fn) -> float:
    """CPU seconds of this process (not wall): on a machine that other jobs share, the time
    the computation itself took, for the peak and the updates alike."""
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def counted_work(module: torch.nn.Module, batch: dict) -> dict[str, float]:
    """GFLOP of one forward + backward, by kind (convolutions, matrix products)."""
    counter = FlopCounterMode(display=False)
    with counter:
        module.compute_losses(batch)["loss"].backward()
    module.zero_grad(set_to_none=True)
    kinds: dict[str, float] = defaultdict(float)
    for op, flops in counter.get_flop_counts()["Global"].items():
        kind = "convolutions" if "conv" in str(op) else "matrix products"
        kinds[kind] += flops / 1e9
    return dict(kinds)


def one_model(name: str, threads: int, repeats: int, peak: float) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = compose(["experiment=quick", f"model={name}"], Path(tmp))
    if not Path(cfg.data.path).exists():
        sys.exit(f"bench_roofline: no dataset at {cfg.data.path}; run `make collect` first")
    torch.manual_seed(0)
    d = DataConfig.coerce(cfg.data)
    dm = DemoDataModule.from_config(d)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))  # drawn first: the same batch for every model
    model_keys, loss_keys = split_model_keys(name, plain_dict(cfg.model))
    module = build_module(name, joint_dim=dm.joint_dim, model=model_keys, loss=loss_keys,
                          lr=1e-3, normalizer=dm.normalizer.to_dict(),
                          image_size=list(dm.image_size), frame_gain=d.frame_gain)
    if d.frame_gain > 0:
        module.fit_frame_mean(dm.mean_frame())
    opt = torch.optim.Adam(module.parameters(), lr=1e-3)
    module.train()
    torch.set_num_threads(threads)
    with no_uninitialised_fill():
        work = counted_work(module, batch)

        def update() -> None:
            opt.zero_grad(set_to_none=True)
            module.compute_losses(batch)["loss"].backward()
            opt.step()

        update()  # warm-up
        sec = statistics.median(_seconds(update) for _ in range(repeats))
    total = sum(work.values())
    frames = int(batch["mask"].numel())
    achieved = total / sec
    print(f"| {name} | {frames} | {work.get('convolutions', 0):.1f} | "
          f"{work.get('matrix products', 0):.1f} | {sec:.3f} | {achieved:.1f} | "
          f"{100 * achieved / peak:.0f}% | {sec / (total / peak):.2f}x |")


def conv_layers(frames: int = 660, size: int = 64) -> None:
    """GFLOP/s of each layer of the proposed model's FCN (filters 30, 30, 40; kernel 3, stride
    2) alone, forward and forward + backward; the first layer's input needs no gradient."""
    print(f"\nthe proposed model's FCN, layer by layer ({frames} frames, channels_last):\n")
    print("| layer | map | forward s | GFLOP/s | forward + backward s | GFLOP/s |")
    print("| --- | --- | --- | --- | --- | --- |")
    chans, hw = [3, 30, 30, 40], size
    for i, (cin, cout) in enumerate(zip(chans[:-1], chans[1:], strict=True)):
        conv = torch.nn.Conv2d(cin, cout, 3, 2, 1).to(memory_format=torch.channels_last)
        x = torch.rand(frames, cin, hw, hw).contiguous(memory_format=torch.channels_last)
        x.requires_grad_(i > 0)
        flops = 2 * frames * (hw // 2) ** 2 * cout * cin * 9 / 1e9

        def fwd(conv: torch.nn.Module = conv, x: torch.Tensor = x) -> None:
            with torch.no_grad():
                conv(x)

        def fwd_bwd(conv: torch.nn.Module = conv, x: torch.Tensor = x) -> None:
            conv(x).sum().backward()

        fwd(), fwd_bwd()  # warm-up
        f = min(_seconds(fwd) for _ in range(3))
        fb = min(_seconds(fwd_bwd) for _ in range(3))
        passes = 3 if i > 0 else 2  # forward, weight gradient (and input gradient)
        print(f"| {cin} -> {cout} | {hw} -> {hw // 2} | {f:.3f} | {flops / f:.0f} | {fb:.3f} | "
              f"{passes * flops / fb:.0f} |")
        hw //= 2


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=list(table_models()))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    peak = matmul_peak(a.threads)
    print(f"quick preset, one update, fp32, {a.threads} torch thread(s); "
          f"peak (2048^2 fp32 matrix product): {peak:.1f} GFLOP/s\n")
    print("| model | frames per update | conv GFLOP | matmul GFLOP | s per update | "
          "achieved GFLOP/s | of peak | bound on speed-up |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in a.models:
        one_model(name, a.threads, a.repeats, peak)
    conv_layers()


if __name__ == "__main__":
    main()
