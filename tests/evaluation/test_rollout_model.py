"""A trained tiny model end to end through ``dava-eval``: CSV, metrics, videos that decode."""

from __future__ import annotations

import json

import imageio.v2 as iio
import numpy as np
import pandas as pd
import pytest
from dava_core.experiments.evaluate_cli import main

HORIZON = 6


def test_trained_model_end_to_end(tiny_checkpoint, tmp_path, capsys) -> None:
    out = tmp_path / "eval"
    rc = main(["--checkpoint", str(tiny_checkpoint), "--motions", "picking", "dragging",
               "--trials", "3", "--horizon", str(HORIZON), "--videos", "1", "--out", str(out),
               "--record-states", "--quiet", "--threads", "1"])
    assert rc == 0, capsys.readouterr().err
    df = pd.read_csv(out / "trials.csv")
    assert len(df) == 6 and set(df.motion) == {"picking", "dragging"}
    assert (df.steps == HORIZON).all()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success/picking/trials"] == 3.0 and "success/dragging/rate" in metrics
    videos = sorted((out / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["dragging_trial000.mp4", "picking_trial000.mp4"]
    for v in videos:
        frames = [f for f in iio.get_reader(v)]
        assert len(frames) == HORIZON + 1
        assert frames[-1].shape == (256, 256, 3)
    assert df.video.notna().sum() == 2
    assert "picking" in capsys.readouterr().out
    # --record-states saved every LSTM state of the real model, per trial and step
    with np.load(out / "states_picking.npz") as states:
        lstm = [states[k] for k in states.files if "state/lstm" in k or k.endswith("lstm")]
        assert lstm, f"no LSTM states recorded: {states.files}"
        assert lstm[0].shape[:2] == (3, HORIZON) and np.isfinite(lstm[0]).all()
        assert np.abs(np.diff(lstm[0], axis=1)).max() > 0  # the state evolves over steps


def test_run_id_downloads_the_checkpoint(tiny_checkpoint, tmp_path, capsys) -> None:
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    exp = client.create_experiment("rollout-test",
                                   artifact_location=(tmp_path / "artifacts").as_uri())
    run = client.create_run(exp)
    client.log_artifact(run.info.run_id, str(tiny_checkpoint), "checkpoints")
    out = tmp_path / "eval"
    rc = main(["--run-id", run.info.run_id, "--tracking-uri", uri, "--motions", "picking",
               "--trials", "1", "--horizon", "2", "--videos", "0", "--out", str(out), "--quiet"])
    assert rc == 0
    assert len(pd.read_csv(out / "trials.csv")) == 1
    assert "Downloading artifacts" not in capsys.readouterr().err  # no third-party progress bar


@pytest.mark.parametrize("track", [[], ["--track", "lev"]])
@pytest.mark.parametrize("run_id", ["0123456789abcdef0123456789abcdef"])
def test_unknown_run_id_is_a_clear_error(tmp_path, capsys, run_id: str, track) -> None:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    rc = main(["--run-id", run_id, "--tracking-uri", uri, "--out", str(tmp_path / "eval"),
               *track])
    assert rc == 2
    assert run_id in capsys.readouterr().err
    assert not (tmp_path / "eval").exists()
