"""Speed and size of the two baselines (issue 4). Prints figures; asserts nothing.

On batch 5 x T 120 x 64x64 (8 joints) with ``torch.set_num_threads(2)``:
  * seconds per training iteration (compute_losses + backward + Adam step), median;
  * closed-loop ``ModelPolicy.step`` latency at batch 1 (uint8 image + raw joints in, raw
    joints + info out; the step includes the next-image prediction), p50 / p99 in ms;
  * the proposed ``active_layered`` timed the same way in the same run, as the reference
    (``--no-reference`` skips it);
  * multiply-accumulates of one teacher-forced forward pass (conv / linear / LSTM layers,
    counted with hooks): a machine-independent figure to read noisy timings against;
  * a table of the parameter counts of all six registered models (64x64, 8 joints).

Usage: .venv/bin/python benchmarks/bench_baselines.py [--iters 5] [--threads 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from dava_core.data.datamodule import Collate
from dava_core.evaluation.policy import ModelPolicy
from dava_core.models.registry import available_models, build_module

BATCH, STEPS, SIZE, JOINTS = 5, 120, 64, 8
BASELINES = ("vanilla_fcn", "fcn_attention")
REFERENCE = "active_layered"


def build(name: str, device: str) -> torch.nn.Module:
    torch.manual_seed(0)
    return build_module(name, joint_dim=JOINTS, image_size=[SIZE, SIZE]).to(device)


def synthetic_batch(device: str) -> dict[str, torch.Tensor]:
    """A training batch as the data module builds it: random uint8 frames, normalised joints and
    command targets, through the data module's own ``Collate`` (so the keys cannot go stale)."""
    g = torch.Generator().manual_seed(0)
    items = [{"image": torch.randint(0, 256, (STEPS, SIZE, SIZE, 3), dtype=torch.uint8,
                                     generator=g),
              "joint": 0.1 + 0.8 * torch.rand(STEPS, JOINTS, generator=g),
              "target": 0.1 + 0.8 * torch.rand(STEPS, JOINTS, generator=g),  # the labels
              "neutral": torch.zeros(STEPS, dtype=torch.bool)} for _ in range(BATCH)]
    return {k: v.to(device) for k, v in Collate()(items).items()}


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def seconds_per_iteration(module, batch: dict[str, torch.Tensor], iters: int,
                          device: str) -> float:
    """Median over ``iters`` Adam iterations, after one warm-up iteration."""
    opt = torch.optim.Adam(module.parameters(), lr=1e-3)
    module.train()
    times = []
    for i in range(iters + 1):
        _sync(device)
        t0 = time.perf_counter()
        loss = module.compute_losses(batch)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        _sync(device)
        if i > 0:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def step_latency_ms(module, device: str, steps: int = 300, warmup: int = 20
                    ) -> tuple[float, float]:
    """(p50, p99) of one closed-loop policy step at batch 1, feeding back its own joints."""
    policy = ModelPolicy(module, device)
    policy.reset(1)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (8, 1, SIZE, SIZE, 3), dtype=np.uint8)
    joint = np.zeros((1, JOINTS), np.float32)
    lat = []
    for i in range(steps + warmup):
        t0 = time.perf_counter()
        joint, _ = policy.step(frames[i % len(frames)], joint)
        if i >= warmup:
            lat.append((time.perf_counter() - t0) * 1e3)
    return float(np.percentile(lat, 50)), float(np.percentile(lat, 99))


def forward_gmacs(module, batch: dict[str, torch.Tensor]) -> float:
    """Multiply-accumulates (1e9) of ``compute_losses`` on ``batch``: conv, transposed conv,
    linear, LSTM / LSTMCell layers (everything else is elementwise and not counted; the core
    model's fused LSTM bank bypasses its cells, ~0.02 GMAC here, so it is missing)."""
    total = [0]

    def hook(layer: torch.nn.Module, inputs: tuple, output) -> None:
        x = inputs[0]
        if isinstance(layer, torch.nn.Conv2d):
            k = layer.kernel_size[0] * layer.kernel_size[1]
            total[0] += output.numel() * layer.in_channels // layer.groups * k
        elif isinstance(layer, torch.nn.ConvTranspose2d):
            k = layer.kernel_size[0] * layer.kernel_size[1]
            total[0] += x.numel() * layer.out_channels // layer.groups * k
        elif isinstance(layer, torch.nn.Linear):
            total[0] += output.numel() * layer.in_features
        elif isinstance(layer, torch.nn.LSTM | torch.nn.LSTMCell):
            steps = x.numel() // x.shape[-1]
            total[0] += steps * 4 * layer.hidden_size * (layer.input_size + layer.hidden_size)

    kinds = (torch.nn.Conv2d, torch.nn.ConvTranspose2d, torch.nn.Linear, torch.nn.LSTM,
             torch.nn.LSTMCell)
    handles = [m.register_forward_hook(hook) for m in module.modules() if isinstance(m, kinds)]
    try:
        with torch.no_grad():
            module.compute_losses(batch)
    finally:
        for h in handles:
            h.remove()
    return total[0] / 1e9


def parameter_table() -> list[tuple[str, int]]:
    """(name, trainable parameters) of every registered model, proposed first."""
    names = sorted(available_models(), key=lambda n: (n != REFERENCE, n in BASELINES, n))
    return [(n, sum(p.numel() for p in build(n, "cpu").parameters() if p.requires_grad))
            for n in names]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--no-reference", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"batch {BATCH} x T {STEPS} x {SIZE}x{SIZE}, J={JOINTS}, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, device {args.device}")
    batch = synthetic_batch(args.device)
    names = list(BASELINES) + ([] if args.no_reference else [REFERENCE])
    print(f"{'model':<16} {'train s/it':>10} {'step p50 ms':>11} {'p99 ms':>7} "
          f"{'fwd GMAC':>9}")
    for name in names:
        module = build(name, args.device)
        train = seconds_per_iteration(module, batch, args.iters, args.device)
        p50, p99 = step_latency_ms(module, args.device)
        gmac = forward_gmacs(module, batch)
        print(f"{name:<16} {train:>10.3f} {p50:>11.2f} {p99:>7.2f} {gmac:>9.2f}", flush=True)
    print()
    table = parameter_table()
    ref = dict(table)[REFERENCE]
    print(f"{'model':<16} {'parameters':>10} {'vs ' + REFERENCE:>18}")
    for name, count in table:
        print(f"{name:<16} {count:>10,} {count / ref:>17.2f}x")


if __name__ == "__main__":
    main()
