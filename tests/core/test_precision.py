"""trainer.precision=auto: bf16 autocast only where the hardware computes bf16 natively."""

from __future__ import annotations

import pytest
import torch
from dava_core.training import precision as pr


@pytest.mark.parametrize(("amx", "avx512_bf16", "want"), [
    (True, False, "bf16-mixed"), (False, True, "bf16-mixed"), (False, False, "32-true")])
def test_auto_follows_the_cpu_features(monkeypatch: pytest.MonkeyPatch, amx: bool,
                                       avx512_bf16: bool, want: str) -> None:
    from dava_core.models.encoder import cpu_has_native_bf16

    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)
    cpu_has_native_bf16.cache_clear()  # probed once per process otherwise
    try:
        assert pr.resolve_precision("auto", "cpu") == want
    finally:
        monkeypatch.undo()
        cpu_has_native_bf16.cache_clear()
    # an explicit precision is kept whatever the hardware
    assert pr.resolve_precision("bf16-mixed", "cpu") == "bf16-mixed"
    assert pr.resolve_precision("32-true", "cpu") == "32-true"


def test_this_machine_resolves_to_what_it_computes_natively() -> None:
    native = torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported()
    assert pr.resolve_precision("auto", "cpu") == ("bf16-mixed" if native else "32-true")


def test_unknown_precision_is_refused() -> None:
    with pytest.raises(ValueError, match="precision 'bf17': valid: auto, 32-true"):
        pr.resolve_precision("bf17")
