"""Speed and memory of the attention model family (issue 3). Prints figures; asserts nothing.

Per variant, on batch 5 x T 120 x 64x64 with 2 torch threads:
  * seconds per training iteration (forward + backward + Adam step), median of a few;
  * in the same run, FCN1 + FCN2 alone, forward + backward over the same 600 frames;
  * closed-loop ``ModelPolicy.step`` latency, batch 1, p50 / p99 (target p99 < 3 ms);
  * peak memory of one training iteration: peak-RSS growth (Linux clear_refs) and the bytes
    autograd saves for backward (activations).

Usage: .venv/bin/python benchmarks/bench_core.py [--iters 5] [--variants active_layered ...]
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import statistics
import time

import numpy as np
import torch
from dava_core.data.datamodule import Collate
from dava_core.evaluation.policy import ModelPolicy
from dava_core.models.model import VARIANTS
from dava_core.models.registry import build_module

B, T, H, W, J = 5, 120, 64, 64, 8


def make_batch() -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    items = [{"image": torch.randint(0, 256, (T, H, W, 3), dtype=torch.uint8, generator=g),
              "joint": torch.rand(T, J, generator=g),
              "target": torch.rand(T, J, generator=g),  # normalised commands (the labels)
              "neutral": torch.zeros(T, dtype=torch.bool)} for _ in range(B)]
    return Collate()(items)


def time_train(module, batch, iters: int) -> float:
    opt = torch.optim.Adam(module.parameters(), lr=1e-3)
    times = []
    for i in range(iters + 1):
        t0 = time.perf_counter()
        loss = module.compute_losses(batch)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i:  # the first iteration warms allocator and autograd caches
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def time_fcns(module, batch, iters: int) -> float:
    frames = batch["image"].flatten(0, 1)
    fcns = [module.model.fcn_key, module.model.fcn_value]
    times = []
    for i in range(iters + 1):
        t0 = time.perf_counter()
        total = sum(f(frames).square().mean() for f in fcns)
        for f in fcns:
            f.zero_grad(set_to_none=True)
        total.backward()
        if i:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def step_latency(module, n: int = 300) -> tuple[float, float]:
    policy = ModelPolicy(module, "cpu")
    policy.reset(1)
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (1, H, W, 3), dtype=np.uint8)
    joint = rng.random((1, J), dtype=np.float32)
    lat = []
    for i in range(n + 20):
        t0 = time.perf_counter()
        joint, _ = policy.step(img, joint)
        if i >= 20:
            lat.append(time.perf_counter() - t0)
    lat_ms = np.array(lat) * 1e3
    return float(np.percentile(lat_ms, 50)), float(np.percentile(lat_ms, 99))


def _status_kib(field: str) -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise KeyError(field)


def peak_memory(module, batch) -> tuple[float, float]:
    """(peak RSS growth over one training iteration, autograd-saved activations), MiB.

    RSS: Linux resets the peak (VmHWM) on ``echo 5 > /proc/self/clear_refs``; freed set-up
    memory is returned first (malloc_trim) so it cannot hide the iteration's peak."""
    saved = 0

    def pack(t: torch.Tensor) -> torch.Tensor:
        nonlocal saved
        saved += t.numel() * t.element_size()
        return t

    opt = torch.optim.Adam(module.parameters(), lr=1e-3)
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        base = _status_kib("VmRSS")
    except OSError:
        base = None
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        loss = module.compute_losses(batch)["loss"]
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    rss = (_status_kib("VmHWM") - base) / 1024 if base is not None else float("nan")
    return rss, saved / 2**20


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variants", nargs="*", default=list(VARIANTS))
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    batch = make_batch()
    print(f"batch {B} x T {T} x {H}x{W}, J={J}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    print(f"{'variant':<16} {'train s/it':>10} {'FCNs s':>8} {'ratio':>6} "
          f"{'step p50 ms':>11} {'p99 ms':>7} {'peak MiB':>9} {'saved MiB':>9}")
    for name in args.variants:
        module = build_module(name, joint_dim=J)
        train = time_train(module, batch, args.iters)
        fcn = time_fcns(module, batch, args.iters)
        p50, p99 = step_latency(module)
        peak, saved = peak_memory(module, batch)
        print(f"{name:<16} {train:>10.3f} {fcn:>8.3f} {train / fcn:>6.2f} "
              f"{p50:>11.2f} {p99:>7.2f} {peak:>9.1f} {saved:>9.1f}", flush=True)


if __name__ == "__main__":
    main()
