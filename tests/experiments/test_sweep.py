"""Sweep plumbing in-process: the start-up check's exit and the store-preparing callback. The
sweep itself runs with the real ``dava-train`` in ``test_e2e.py`` (failed job, re-run, resume)."""

from __future__ import annotations

from pathlib import Path

import pytest
from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr
from hydra import compose, initialize_config_module


def test_bad_config_exits_non_zero_with_its_message(
    tracking_uri: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        cfg = compose("config", ["trainer.max_epochs=-1", f"tracking.uri={tracking_uri}"])
    with pytest.raises(SystemExit) as exit_:
        dc.check_or_exit(cfg, check_dataset=False)
    assert exit_.value.code == 2
    assert "dava-train: error: trainer.max_epochs must be a positive number" in (
        capsys.readouterr().err)


def test_callback_prepares_the_store_once_before_the_jobs(tracking_uri: str) -> None:
    with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
        cfg = compose("config", [f"tracking.uri={tracking_uri}"])
    tr.InitTrackingCallback().on_multirun_start(cfg)
    assert tr.connect(tracking_uri).get_experiment_by_name("dava-quick") is not None
