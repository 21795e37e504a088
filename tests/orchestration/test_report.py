"""dava-report from real runs in a real sqlite store: layout, counts, exclusions, intervals."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest
from dava_core.experiments import cells, report
from dava_core.experiments import tracking as tr

# (model, seed) -> successes per motion out of 30
COUNTS = {
    ("active_layered", 0): (27, 30, 26), ("active_layered", 1): (25, 29, 24),
    ("active_layered", 2): (28, 30, 27),
    ("vanilla_fcn", 0): (0, 20, 0), ("vanilla_fcn", 1): (1, 19, 0), ("vanilla_fcn", 2): (0, 21, 1),
    ("passive_single", 0): (0, 9, 0), ("passive_single", 1): (0, 10, 0),
    ("passive_single", 2): (1, 8, 0),
    ("expert", 0): (30, 30, 29),
}


def _populate(uri: str, experiment: str = "table1-smoke") -> dict[str, str]:
    client = tr.connect(uri)
    ids: dict[str, str] = {}
    for (model, seed), ks in COUNTS.items():
        cell = cells.open_cell(client, experiment, model=model, seed=seed, cfg={"x": 1},
                            preset="smoke", sweep="table1", dataset_checksum="d" * 64)
        with cells.run_guard(client, cell.run_id):
            for epoch in range(5):
                tr.log_metrics(client, cell.run_id, {tr.VAL_LOSS_JOINT: 1 / (epoch + 1 + seed)},
                               step=epoch)
            tr.log_metrics(client, cell.run_id, tr.success_metrics(
                {m: (k, 30) for m, k in zip(tr.MOTIONS, ks, strict=True)}))
        ids[f"{model}-s{seed}"] = cell.run_id
    failed = cells.open_cell(client, experiment, model="passive_single", seed=3, cfg={"x": 1})
    tr.log_metrics(client, failed.run_id, tr.success_metrics({"picking": (30, 30)}))
    cells.fail_run(client, failed.run_id, RuntimeError("rollout crashed: simulation unstable"))
    ids["failed"] = failed.run_id
    running = cells.open_cell(client, experiment, model="fcn_attention", seed=0, cfg={"x": 1})
    ids["running"] = running.run_id
    return ids


def test_wilson_interval_known_values() -> None:
    # Closed form for k = 0: [0, z^2 / (n + z^2)].
    z2 = report.Z95**2
    assert report.wilson_interval(0, 30) == pytest.approx((0.0, z2 / (30 + z2)))
    # 27/30: (0.7438, 0.9654), as in Wilson (1927) / Newcombe (1998) tables.
    assert report.wilson_interval(27, 30) == pytest.approx((0.7438, 0.9654), abs=1e-4)
    lo, hi = report.wilson_interval(15, 30)
    assert lo == pytest.approx(1 - hi) and lo == pytest.approx(0.3315, abs=1e-4)
    assert all(math.isnan(v) for v in report.wilson_interval(0, 0))


def test_report_from_real_runs(tracking_uri: str, tmp_path: Path) -> None:
    ids = _populate(tracking_uri)
    out = tmp_path / "reports"
    assert report.main(["--experiment", "table1-smoke", "--out", str(out),
                        "--tracking-uri", tracking_uri]) == 0
    folder = out / "table1-smoke"
    for name in ("success_rates.md", "success_rates.csv", "success_rates.tex",
                 "success_rates_per_seed.csv", "learning_curves.png"):
        assert (folder / name).stat().st_size > 0, name

    table = pd.read_csv(folder / "success_rates.csv", index_col=0)
    assert list(table.index) == ["Picking (close object)", "Dragging (distant object)",
                                 "Consecutive"]
    assert list(table.columns) == ["Active+Layered", "Vanilla FCN", "FCN Attention",
                                   "Active+Single", "Passive+Layered", "Passive+Single", "Expert"]
    assert table.loc["Picking (close object)", "Active+Layered"].startswith(
        "27/30 25/30 28/30; 26.7 ± 1.5; [")
    assert table.loc["Dragging (distant object)", "Expert"].startswith("30/30; [")
    # The FAILED seed-3 run logged 30/30 picking: excluded, so Passive+Single keeps 3 seeds.
    assert table.loc["Picking (close object)", "Passive+Single"].startswith("0/30 0/30 1/30;")
    # fcn_attention has only a RUNNING run: no numbers.
    assert table.loc["Consecutive", "FCN Attention"] == report.EMPTY

    per_seed = pd.read_csv(folder / "success_rates_per_seed.csv")
    assert len(per_seed) == 10 * 3
    assert per_seed["count"].dtype.kind == "i" and (per_seed["trials"] == 30).all()
    row = per_seed[(per_seed.model == "vanilla_fcn") & (per_seed.seed == 2)
                   & (per_seed.motion == "dragging")].iloc[0]
    assert (row["count"], row["run_id"]) == (21, ids["vanilla_fcn-s2"])
    assert row["wilson_low"] == pytest.approx(report.wilson_interval(21, 30)[0])
    assert ids["failed"] not in set(per_seed.run_id)

    md = (folder / "success_rates.md").read_text()
    assert "| Motion Type | Active+Layered | Vanilla FCN |" in md
    assert "27/30 vs 26.7/30" in md and "9/30 vs 9.0/30" in md  # paper beside ours
    assert "learning_curves.png" in md and "d" * 64 in md
    excluded = md.split("Runs excluded:")[1]
    assert ids["failed"] in excluded and "status FAILED" in excluded
    assert "rollout crashed" in excluded
    assert ids["running"] in excluded and "status RUNNING" in excluded
    used = md.split("Runs used:")[1].split("Runs excluded:")[0]
    assert all(ids[k] in used for k in ids if k not in ("failed", "running"))
    tex = (folder / "success_rates.tex").read_text()
    assert r"\begin{tabular}" in tex and r"$\pm$" in tex and "Active+Layered" in tex


def test_newest_finished_run_of_a_cell_wins(tracking_uri: str, tmp_path: Path) -> None:
    client = tr.connect(tracking_uri)
    for k in (3, 7):
        cell = cells.open_cell(client, "e", model="active_single", seed=0, cfg={"k": k})
        tr.log_metrics(client, cell.run_id, tr.success_metrics({"picking": (k, 30)}))
        cells.finish_run(client, cell.run_id)
    used, excluded = report.select_runs(report.load_runs(client, "e"))
    assert len(used) == 1 and used.iloc[0]["success/picking/count"] == 7
    assert excluded.iloc[0]["reason"].startswith("superseded")


def test_unknown_or_empty_experiment_lists_existing(tracking_uri: str, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    client = tr.connect(tracking_uri)
    tr.get_or_create_experiment(client, "empty-one")
    tr.get_or_create_experiment(client, "table1-quick")
    args = ["--out", str(tmp_path), "--tracking-uri", tracking_uri]
    assert report.main(["--experiment", "nope", *args]) == 2
    err = capsys.readouterr().err
    assert "no experiment 'nope'" in err and "empty-one, table1-quick" in err
    assert report.main(["--experiment", "empty-one", *args]) == 2
    assert "has no runs" in capsys.readouterr().err
