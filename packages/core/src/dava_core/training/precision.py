"""``trainer.precision: auto``: bf16 autocast where the hardware computes bf16 natively, fp32
elsewhere.

bf16 autocast pays only on hardware that has bf16 arithmetic: on a CPU with AMX-bf16 (where
the quick recipe was tuned) an Active+Layered update (batch 5 x 120 steps, 64x64) takes 0.38 s
against fp32's 0.48 at 2 threads; on a CPU without it (AVX2 only, e.g. the AMD EPYC machines
measured on 2026-12-17) it is emulated: 8.0 s against fp32's 1.1 at 1 thread, and the Vanilla
FCN's LSTM fails in oneDNN ("could not create a primitive descriptor"). ``auto`` picks
``bf16-mixed`` only where it is native (``benchmarks/bench_precision.py`` prints both).
"""

from __future__ import annotations

import torch

from dava_core.models.encoder import cpu_has_native_bf16

AUTO = "auto"
PRECISIONS: tuple[str, ...] = (AUTO, "32-true", "bf16-mixed", "16-mixed", "64-true")


def native_bf16(accelerator: str = "cpu") -> bool:
    """Whether ``accelerator`` computes bf16 natively: CUDA with bf16 support, or a CPU with
    AMX tiles or AVX512-BF16 (torch's own CPU feature probes)."""
    if accelerator in ("gpu", "cuda", "auto") and torch.cuda.is_available():
        return bool(torch.cuda.is_bf16_supported())
    return cpu_has_native_bf16()


def resolve_precision(precision: str, accelerator: str = "cpu") -> str:
    """``auto`` -> ``bf16-mixed`` where bf16 is native, else ``32-true``; anything else is
    returned as it is (after a check that Lightning knows it)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}: valid: {', '.join(PRECISIONS)}")
    if precision != AUTO:
        return precision
    return "bf16-mixed" if native_bf16(accelerator) else "32-true"
