"""What the convolutions' memory layout costs in training. Prints figures; asserts nothing.

Every FCN runs channels_last, in training and evaluation alike
(``dava_core.models.encoder.in_conv_layout``). Per conv stack (the attention family's FCN1, FCN
Attention's key FCN and its decoder, Vanilla FCN's encoder), forward + backward over 360 frames
(one 5 x 72-step batch of the quick recipe), in fp32 and under bf16 autocast: milliseconds,
median of 5, channels_last against plain NCHW (``conv_layout(False)``), and whether outputs and
gradients are bit for bit the same.

Usage: .venv/bin/python benchmarks/bench_conv_layout.py [--threads 1] [--frames 360]
"""

from __future__ import annotations

import argparse
import statistics
import time

import dava_baselines  # noqa: F401  (registers the baselines)
import torch
from dava_core.models.encoder import conv_layout
from dava_core.models.registry import build_module
from torch import nn


def stacks() -> dict[str, tuple[nn.Module, tuple[int, int, int]]]:
    """name -> (a conv stack of a model as built for 64x64 images, its input's (C, H, W))."""
    torch.manual_seed(0)
    family = build_module("active_layered", joint_dim=8, model={}, image_size=[64, 64]).model
    fa = build_module("fcn_attention", joint_dim=8, model={}, image_size=[64, 64]).model
    vf = build_module("vanilla_fcn", joint_dim=8, model={}, image_size=[64, 64]).model
    heads = fa.decoder.net[0].in_channels
    return {
        "attention family FCN1": (family.fcn_key, (3, 64, 64)),
        "FCN Attention key FCN": (fa.key_fcn, (3, 64, 64)),
        "FCN Attention decoder": (fa.decoder, (heads, 32, 32)),
        "Vanilla FCN encoder": (vf.encoder, (3, 64, 64)),
    }


def run(net: nn.Module, x: torch.Tensor, bf16: bool
        ) -> tuple[float, torch.Tensor, list[torch.Tensor]]:
    net.zero_grad()
    start = time.perf_counter()
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        y = net(x)
    y.float().square().mean().backward()
    seconds = time.perf_counter() - start
    return seconds, y.detach().float(), [p.grad.clone() for p in net.parameters()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--frames", type=int, default=360)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{args.frames} frames, {args.threads} thread(s), forward + backward")
    print(f"{'conv stack':24s} {'precision':>9s} {'channels_last ms':>16s} {'NCHW ms':>8s} "
          f"{'speed-up':>8s} {'same values':>11s}")
    for name, (net, shape) in stacks().items():
        x = torch.rand(args.frames, *shape, generator=torch.Generator().manual_seed(1))
        net.train()
        for bf16 in (False, True):
            timings: dict[bool, list[float]] = {True: [], False: []}
            results = {}
            for _ in range(6):  # the first of each is a warm-up
                for channels_last in (True, False):
                    with conv_layout(channels_last):
                        seconds, y, grads = run(net, x, bf16)
                    timings[channels_last].append(seconds)
                    results[channels_last] = (y, grads)
            same = torch.equal(results[True][0], results[False][0]) and all(
                map(torch.equal, results[True][1], results[False][1]))
            ms = {k: 1000 * statistics.median(v[1:]) for k, v in timings.items()}
            print(f"{name:24s} {'bf16' if bf16 else 'fp32':>9s} {ms[True]:16.1f} "
                  f"{ms[False]:8.1f} {ms[False] / ms[True]:8.2f} {str(same):>11s}")


if __name__ == "__main__":
    main()
