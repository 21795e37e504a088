"""The benchmark scripts' synthetic batches still feed the training losses.

The scripts print figures and are not run by CI; their batches went stale once (no command
``target`` after the action labels came in) and both scripts died with a KeyError. This runs
one loss evaluation per model on each script's own batch, at its real size."""

from __future__ import annotations

import functools
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest
import torch

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


@functools.cache  # one import per script, not one per parametrised case
def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _finite_loss(module: torch.nn.Module, batch: dict[str, torch.Tensor]) -> None:
    with torch.no_grad():
        losses = module.compute_losses(batch)
    assert torch.isfinite(losses["loss"]) and losses["loss"] > 0


def test_bench_core_batch_feeds_every_variant() -> None:
    bench = _load("bench_core")
    batch = bench.make_batch()
    assert batch["target"].shape == batch["joint"].shape
    for name in bench.VARIANTS:
        torch.manual_seed(0)
        module = bench.build_module(name, joint_dim=bench.J, image_size=[bench.H, bench.W])
        _finite_loss(module, batch)


@pytest.mark.parametrize("name", ["vanilla_fcn", "fcn_attention", "active_layered"])
def test_bench_baselines_batch_feeds_every_model(name: str) -> None:
    bench = _load("bench_baselines")
    _finite_loss(bench.build(name, "cpu"), bench.synthetic_batch("cpu"))
