"""fp32 against bf16 autocast for one training update of each model on this machine, and what
``trainer.precision=auto`` picks here. Prints figures; asserts nothing.

One update = forward + backward + Adam on a random batch of 5 sequences x 120 steps of 64x64
frames (the quick recipe's shape), median of 3 after one warm-up. bf16 pays only where the CPU
has it natively (AMX-bf16, AVX512-BF16); elsewhere it is emulated and can fail
(dava_core.training.precision).

Usage: .venv/bin/python benchmarks/bench_precision.py [--threads 1] [--models active_layered ...]
"""

from __future__ import annotations

import argparse
import statistics
import time

import dava_baselines  # noqa: F401  (registers the baselines)
import dava_core.models.family  # noqa: F401  (registers the four variants)
import torch
from dava_core.models.registry import build_module
from dava_core.training.precision import native_bf16, resolve_precision

MODELS = ("active_layered", "vanilla_fcn", "fcn_attention")


def _batch(b: int = 5, t: int = 120) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {"image": torch.rand(b, t, 3, 64, 64, generator=g),
            "joint_in": torch.rand(b, t, 8, generator=g), "joint": torch.rand(b, t, 8, generator=g),
            "target": torch.rand(b, t, 8, generator=g),
            "mask": torch.ones(b, t, dtype=torch.bool),
            "neutral": torch.zeros(b, t, dtype=torch.bool), "length": torch.full((b,), t)}


def update_seconds(name: str, bf16: bool, repeats: int = 3) -> float:
    torch.manual_seed(0)
    module = build_module(name, joint_dim=8, image_size=[64, 64])
    opt = torch.optim.Adam(module.parameters(), 1e-3)
    batch = _batch()
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = module.compute_losses(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--models", nargs="+", default=list(MODELS))
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    print(f"CPU capability {torch.backends.cpu.get_cpu_capability()}, native bf16: "
          f"{native_bf16('cpu')}; trainer.precision=auto -> {resolve_precision('auto', 'cpu')}"
          f" ({a.threads} thread(s))")
    print(f"{'model':18s} {'fp32 s/update':>14s} {'bf16 s/update':>14s} {'bf16/fp32':>10s}")
    for name in a.models:
        fp32 = update_seconds(name, bf16=False)
        try:
            bf16 = update_seconds(name, bf16=True)
            print(f"{name:18s} {fp32:14.2f} {bf16:14.2f} {bf16 / fp32:10.2f}")
        except RuntimeError as exc:  # emulated bf16 kernels can be missing (oneDNN LSTM)
            print(f"{name:18s} {fp32:14.2f} {'fails':>14s}  ({str(exc).splitlines()[0][:60]})")


if __name__ == "__main__":
    main()
