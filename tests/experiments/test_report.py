"""dava-report from real runs in a real sqlite store: layout, counts, exclusions, intervals."""

from __future__ import annotations

import math
import subprocess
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
    # the blind reference replays the same plan at every seed: the same counts each time
    ("mean_plan", 0): (15, 16, 14), ("mean_plan", 1): (15, 16, 14),
}


def _populate(uri: str, experiment: str = "table1-smoke", counts: dict | None = None,
              layout_set: str | None = None) -> dict[str, str]:
    client = tr.connect(uri)
    ids: dict[str, str] = {}
    tags = {tr.TAG_LAYOUT_SET: layout_set} if layout_set else None
    for (model, seed), ks in (counts or COUNTS).items():
        cell = cells.open_cell(client, experiment, model=model, seed=seed, cfg={"x": 1},
                               preset="smoke", sweep="table1", dataset_checksum="d" * 64,
                               extra_tags=tags)
        with cells.run_guard(client, cell.run_id):
            for epoch in range(5):
                tr.log_metrics(client, cell.run_id, {tr.VAL_LOSS_JOINT: 1 / (epoch + 1 + seed)},
                               step=epoch)
            tr.log_metrics(client, cell.run_id, tr.success_metrics(
                {m: (k, 30) for m, k in zip(tr.MOTIONS, ks, strict=True)}))
        ids[f"{model}-s{seed}"] = cell.run_id
    if counts is not None:
        return ids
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
                                   "Active+Single", "Passive+Layered", "Passive+Single", "Expert",
                                   "Blind (mean plan)"]
    # the blind replays the same trials at every seed: shown (and its interval taken) once
    assert table.loc["Picking (close object)", "Blind (mean plan)"] == "15/30; [33, 67]%"
    assert table.loc["Picking (close object)", "Active+Layered"].startswith(
        "27/30 25/30 28/30; 26.7 ± 1.5; [")
    assert table.loc["Dragging (distant object)", "Expert"].startswith("30/30; [")
    # The FAILED seed-3 run logged 30/30 picking: excluded, so Passive+Single keeps 3 seeds.
    assert table.loc["Picking (close object)", "Passive+Single"].startswith("0/30 0/30 1/30;")
    # fcn_attention has only a RUNNING run: no numbers.
    assert table.loc["Consecutive", "FCN Attention"] == report.EMPTY

    per_seed = pd.read_csv(folder / "success_rates_per_seed.csv")
    assert len(per_seed) == 12 * 3
    assert per_seed["count"].dtype.kind == "i" and (per_seed["trials"] == 30).all()
    row = per_seed[(per_seed.model == "vanilla_fcn") & (per_seed.seed == 2)
                   & (per_seed.motion == "dragging")].iloc[0]
    assert (row["count"], row["run_id"]) == (21, ids["vanilla_fcn-s2"])
    assert row["wilson_low"] == pytest.approx(report.wilson_interval(21, 30)[0])
    assert ids["failed"] not in set(per_seed.run_id)

    md = (folder / "success_rates.md").read_text()
    assert "| Motion Type | Active+Layered | Vanilla FCN |" in md
    assert "27/30 vs 26.7/30" in md and "9/30 vs 9.0/30" in md  # paper beside ours
    assert "not run vs 15.0/30" in md  # the paper has no blind reference
    assert "sqlite:///" in md and "/tmp" not in md.split("## Provenance")[0].split("from")[1]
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


def test_every_cell_says_what_it_beats(tracking_uri: str, tmp_path: Path) -> None:
    """Pooled counts against the blind (one seed's trials) and against Active+Layered, by a
    one-sided Fisher exact test: above, below, or indistinguishable (≈)."""
    _populate(tracking_uri)
    out = tmp_path / "reports"
    assert report.main(["--experiment", "table1-smoke", "--out", str(out),
                        "--tracking-uri", tracking_uri]) == 0
    comp = pd.read_csv(out / "table1-smoke" / "comparisons.csv")
    assert set(comp["model"]) == {"active_layered", "vanilla_fcn", "passive_single"}

    def row(model: str, motion: str) -> pd.Series:
        return comp[(comp.model == model) & (comp.motion == motion)].iloc[0]

    al = row("active_layered", "picking")  # 80/90 against the blind's 15/30 (not 30/60)
    assert (al["count"], al["trials"], al["blind_count"], al["blind_trials"]) == (80, 90, 15, 30)
    assert al["vs_blind"] == "above blind" and al["p_above_blind"] < 1e-4
    assert al["diff_vs_blind"] == pytest.approx(80 / 90 - 0.5)
    assert al["diff_vs_blind_low"] < al["diff_vs_blind"] < al["diff_vs_blind_high"]
    assert pd.isna(al.get("vs_al"))  # Active+Layered is not compared with itself
    v = row("vanilla_fcn", "picking")  # 1/90: below the blind and below Active+Layered
    assert v["vs_blind"] == "below blind" and v["vs_al"] == "below A+L"
    assert v["p_below_al"] < 1e-10 and v["p_above_al"] > 0.99
    # dragging: Vanilla FCN 60/90 against the blind's 16/30 is within the noise
    v = row("vanilla_fcn", "dragging")
    assert v["vs_blind"] == "≈ blind" and min(v["p_above_blind"], v["p_below_blind"]) >= 0.05
    assert v["diff_vs_blind_low"] < 0 < v["diff_vs_blind_high"]
    # a swap of the two samples swaps the one-sided p-values
    assert report.one_sided_p(60, 90, 16, 30) == pytest.approx(v["p_above_blind"])
    assert report.one_sided_p(16, 30, 60, 90) == pytest.approx(v["p_below_blind"])
    md = (out / "table1-smoke" / "success_rates.md").read_text()
    assert "## What each cell beats" in md and "≈ blind (p " in md and "above blind (p " in md


def test_newcombe_interval_known_value() -> None:
    # Newcombe (1998), Table II, example (e): 56/70 vs 48/80 -> [0.0524, 0.3339]
    lo, hi = report.newcombe_interval(56, 70, 48, 80)
    assert (lo, hi) == pytest.approx((0.0524, 0.3339), abs=1e-4)


def test_report_shows_one_layout_set(tracking_uri: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    """Selection runs never enter the test table (and the other way round); a selection report
    goes to its own folder, so it cannot overwrite a committed test table."""
    _populate(tracking_uri, "mix", {("active_layered", 0): (1, 2, 3)}, layout_set="test")
    _populate(tracking_uri, "mix", {("active_layered", 1): (9, 9, 9)}, layout_set="selection")
    out = tmp_path / "reports"
    args = ["--experiment", "mix", "--out", str(out), "--tracking-uri", tracking_uri]
    assert report.main(args) == 0
    test = pd.read_csv(out / "mix" / "success_rates.csv", index_col=0)
    assert test.loc["Picking (close object)", "Active+Layered"].startswith("1/30;")
    assert "evaluated on the selection layouts" in (out / "mix" / "success_rates.md").read_text()
    assert report.main([*args, "--layout-set", "selection"]) == 0
    sel = pd.read_csv(out / "mix-selection" / "success_rates.csv", index_col=0)
    assert sel.loc["Picking (close object)", "Active+Layered"].startswith("9/30;")
    _populate(tracking_uri, "only-test", {("active_layered", 0): (1, 2, 3)}, layout_set="test")
    assert report.main(["--experiment", "only-test", "--out", str(out), "--tracking-uri",
                        tracking_uri, "--layout-set", "selection"]) == 2
    assert "no FINISHED run with success metrics on the selection layouts" in \
        capsys.readouterr().err


def test_epochs_to_a_loss_is_the_first_validation_at_or_below_it() -> None:
    history = [(5, 19, 0.9), (1, 9, 2.0), (9, 29, 1.5), (2, 39, 0.5)]
    assert report.epochs_to_loss(history, 1.0) == 20
    assert report.epochs_to_loss(history, 0.5) == 40
    assert report.epochs_to_loss(history, 0.1) is None
    # a step logged twice (a resumed fit): its last entry counts
    assert report.epochs_to_loss([(1, 9, 0.1), (7, 9, 3.0), (8, 19, 0.2)], 1.0) == 20


def test_loss_jump_is_the_rise_above_the_best_so_far() -> None:
    assert report.loss_jump([(0, 0, 1.0), (1, 1, 0.5), (2, 2, 0.2)]) == 1.0  # falls throughout
    assert report.loss_jump([(0, 0, 1.0), (1, 1, 0.1), (2, 2, 0.5), (3, 3, 0.05)]) == \
        pytest.approx(5.0)
    # a step logged twice (a resumed fit): the later entry counts, whatever the order given
    assert report.loss_jump([(9, 1, 0.1), (0, 0, 1.0), (1, 1, 0.9), (2, 2, 0.2)]) == \
        pytest.approx(2.0)
    assert math.isnan(report.loss_jump([(0, 0, 1.0)]))


def test_lever_table_from_tagged_runs(tracking_uri: str, tmp_path: Path, capsys) -> None:
    """dava-report --levers: per lever and model, counts per seed and pooled, and the verdict
    against the baseline lever of the same model, from the runs' dava.lever tags."""
    client = tr.connect(tracking_uri)
    counts = {("baseline", 0): (5, 20, 1), ("baseline", 1): (7, 18, 2),
              ("chunking", 0): (25, 22, 20), ("chunking", 1): (27, 20, 22),
              ("untagged", 0): (30, 30, 30)}
    for (lever, seed), ks in counts.items():
        tags = {tr.TAG_LAYOUT_SET: "selection"}
        if lever != "untagged":
            tags[tr.TAG_LEVER] = lever
        cell = cells.open_cell(client, "lev", model="active_layered", seed=seed,
                               cfg={"lever": lever, "torch_threads": seed + 1}, extra_tags=tags)
        tr.log_metrics(client, cell.run_id, tr.success_metrics(
            {m: (k, 30) for m, k in zip(tr.MOTIONS, ks, strict=True)}))
        tr.log_metrics(client, cell.run_id, {
            "failure/picking/never_grasped": 30 - ks[0] - 2, "failure/picking/not_lifted": 2,
            "time/fit_s": 600.0 * (seed + 1)})
        # validation every 10 epochs; chunking's seed 0 is at 1.4e-3 after 10 epochs already
        first = 1.4e-3 if (lever, seed) == ("chunking", 0) else 5e-3
        tr.log_metrics(client, cell.run_id, {tr.VAL_LOSS_JOINT: first}, step=9)
        tr.log_metrics(client, cell.run_id, {tr.VAL_LOSS_JOINT: 1e-3 * (seed + 1)}, step=19)
        if lever == "chunking":  # a spike at epoch 3 for seed 0: 6.0 after a best of 0.4
            curve = [1.0, 0.5, 0.4, 6.0 if seed == 0 else 0.35, 0.3]
            for epoch, loss in enumerate(curve):
                tr.log_metrics(client, cell.run_id, {"train/loss": loss}, step=epoch)
        cells.finish_run(client, cell.run_id)
    for seed in (0, 1, 2):  # the blind reference at three seeds: the same trials each time
        cell = cells.open_cell(client, "lev", model="mean_plan", seed=seed, cfg={},
                               extra_tags={tr.TAG_LAYOUT_SET: "selection",
                                           tr.TAG_LEVER: "baseline"})
        tr.log_metrics(client, cell.run_id, tr.success_metrics(
            {m: (12, 30) for m in tr.MOTIONS}))
        cells.finish_run(client, cell.run_id)
    out = tmp_path / "reports"
    assert report.main(["--experiment", "lev", "--levers", "--out", str(out),
                        "--tracking-uri", tracking_uri]) == 0
    frame = pd.read_csv(out / "lev-levers" / "levers.csv")
    assert set(frame["lever"]) == {"baseline", "chunking"}  # the untagged run is no lever
    blind = frame[(frame.model == "mean_plan") & (frame.motion == "picking")].iloc[0]
    # one measurement, not the same 30 trials counted three times
    assert (blind["per_seed"], blind["count"], blind["trials"]) == ("12/30", 12, 30)
    row = frame[(frame.lever == "chunking") & (frame.motion == "picking")].iloc[0]
    assert (row["per_seed"], row["count"], row["trials"]) == ("25/30 27/30", 52, 60)
    assert row["vs_baseline"] == "above baseline" and row["p_above_baseline"] < 1e-6
    drag = frame[(frame.lever == "chunking") & (frame.motion == "dragging")].iloc[0]
    assert drag["vs_baseline"] == "≈ baseline"  # 42/60 against 38/60
    # every model row is also compared with the blind reference (12/30 on every motion)
    assert row["vs_blind"] == "above blind" and row["p_above_blind"] < 1e-4  # 52/60
    base_pick = frame[(frame.lever == "baseline") & (frame.model == "active_layered")
                      & (frame.motion == "picking")].iloc[0]
    assert base_pick["vs_blind"] == "below blind"  # 12/60 against 12/30
    assert drag["vs_blind"] == "above blind"  # 42/60 against 12/30
    assert pd.isna(blind["vs_blind"])  # the reference is not compared with itself
    # what the failed trials failed at, pooled over the seeds, most frequent first
    assert row["failures"] == "never_grasped 4, not_lifted 4"
    assert frame[(frame.lever == "baseline") & (frame.motion == "picking")].iloc[0][
        "failures"] == "never_grasped 44, not_lifted 4"
    assert frame[frame.lever == "baseline"]["vs_baseline"].isna().all()
    md = (out / "lev-levers" / "levers.md").read_text()
    assert "| chunking | Active+Layered | picking | 0 1 | 25/30 27/30 | 52/60 | above" in md
    assert row["run_ids"] in md and len(row["run_ids"].split()) == 2  # the runs it names
    # runs without trials.csv: where the successes fall is not computed, and it says so
    assert "Not computed: the blind reference's run has no trials.csv." in md
    assert not (out / "lev-levers" / "blind_overlap.csv").exists()
    # the training of each lever, per seed: last validation joint loss, fit minutes
    # and the threads each seed's fit ran on (another thread count is another fit)
    # and the largest rise of the training loss above its best so far (- : none logged)
    # and the epochs it took to reach the baseline's median last validation loss (1.5e-3)
    assert "| chunking | Active+Layered | 0 1 | 1.00e-03 2.00e-03 | 10 20 | 1 2 | x15.0 x1.0 " \
        "| 10 never |" in md
    assert "| baseline | Active+Layered | 0 1 | 1.00e-03 2.00e-03 | 10 20 | 1 2 | - - " \
        "| 20 never |" in md
    assert "Active+Layered 1.50e-03" in md
    # and the commits of those runs only (the untagged run's is not among them)
    assert md.count("- Commit(s):") == 1 and set(frame["commits"]) == {row["commits"]}
    # on the test layouts there are no lever runs: one clear error
    assert report.main(["--experiment", "lev", "--levers", "--layout-set", "test", "--out",
                        str(out), "--tracking-uri", tracking_uri]) == 2

    # a baseline composed of named runs (say, the plain fits at the levers' thread count):
    # chunking's seed 0 and baseline's seed 1, by id prefix, whatever their tags
    ids = {(r.lever, int(r.seed)): r.run_id for r in report.load_runs(client, "lev").itertuples()
           if r.model == "active_layered" and r.lever}
    composed = [ids[("chunking", 0)][:10], ids[("baseline", 1)]]
    assert report.main(["--experiment", "lev", "--levers", "--baseline", "plain", "--out",
                        str(out), "--tracking-uri", tracking_uri,
                        "--baseline-runs", *composed]) == 0
    vs = pd.read_csv(out / "lev-levers-vs-plain" / "levers.csv")
    plain = vs[(vs.lever == "plain") & (vs.motion == "picking")].iloc[0]
    assert (plain["per_seed"], plain["count"]) == ("25/30 7/30", 32)
    chunk = vs[(vs.lever == "chunking") & (vs.motion == "picking")].iloc[0]
    assert chunk["vs_baseline"] == "above plain"  # 52/60 against 32/60
    old_base = vs[(vs.lever == "baseline") & (vs.model == "active_layered")]
    assert set(old_base["vs_baseline"].str.endswith("plain")) == {True}
    # the blind reference keeps its own lever; the main table is not overwritten
    assert "mean_plan" in set(vs[vs.lever == "baseline"]["model"])
    assert set(pd.read_csv(out / "lev-levers" / "levers.csv")["lever"]) == {"baseline",
                                                                           "chunking"}
    capsys.readouterr()
    for extra, needle in (
            (["--baseline-runs", "ffff0000"], "no run(s) of the experiment start with it"),
            (["--baseline-runs", ids[("chunking", 0)], ids[("baseline", 0)]],
             "are the same model and seed"),
            (["--baseline-runs", ""], "run(s) of the experiment start with it")):
        assert report.main(["--experiment", "lev", "--levers", "--out", str(out),
                            "--tracking-uri", tracking_uri, *extra]) == 2
        assert needle in capsys.readouterr().err, extra
    assert report.main(["--experiment", "lev", "--out", str(out), "--tracking-uri",
                        tracking_uri, "--baseline-runs", ids[("baseline", 0)]]) == 2
    assert "give --levers too" in capsys.readouterr().err


def test_lever_table_compares_each_model_with_active_layered_under_the_same_lever(
        tracking_uri: str, tmp_path: Path) -> None:
    """A lever applied to several models: every other model's row says where it stands
    against Active+Layered under that lever (not under another lever, not the reference)."""
    client = tr.connect(tracking_uri)
    counts = {("tool", "active_layered"): (27, 20, 20), ("tool", "passive_layered"): (8, 19, 21),
              ("other", "passive_layered"): (30, 30, 30), ("tool", "mean_plan"): (12, 12, 12)}
    for (lever, model), ks in counts.items():
        cell = cells.open_cell(client, "levm", model=model, seed=0, cfg={"lever": lever},
                               extra_tags={tr.TAG_LAYOUT_SET: "selection", tr.TAG_LEVER: lever})
        tr.log_metrics(client, cell.run_id, tr.success_metrics(
            {m: (k, 30) for m, k in zip(tr.MOTIONS, ks, strict=True)}))
        cells.finish_run(client, cell.run_id)
    out = tmp_path / "reports"
    assert report.main(["--experiment", "levm", "--levers", "--out", str(out),
                        "--tracking-uri", tracking_uri]) == 0
    frame = pd.read_csv(out / "levm-levers" / "levers.csv").set_index(["lever", "model",
                                                                       "motion"])
    pick = frame.loc[("tool", "passive_layered", "picking")]
    assert pick["vs_al"] == "below A+L" and pick["p_below_al"] < 1e-4  # 8/30 against 27/30
    assert pick["diff_vs_al"] == pytest.approx(8 / 30 - 27 / 30)
    assert pick["diff_vs_al_low"] < pick["diff_vs_al"] < pick["diff_vs_al_high"] < 0
    assert frame.loc[("tool", "passive_layered", "dragging"), "vs_al"] == "≈ A+L"  # 19 vs 20
    # no Active+Layered run under "other"; A+L itself and the reference are not compared
    for key in (("other", "passive_layered", "picking"), ("tool", "active_layered", "picking"),
                ("tool", "mean_plan", "picking")):
        assert pd.isna(frame.loc[key, "vs_al"]), key
    md = (out / "levm-levers" / "levers.md").read_text()
    assert "| tool | Passive+Layered | picking | 0 | 8/30 | 8/30 |" in md
    assert "below A+L (-63%, p " in md


def _trials(successes: dict[str, list[bool]], shift: float = 0.0) -> pd.DataFrame:
    """A trials.csv frame: trial i of a motion stands at layout x = i (+ shift: other layouts)."""
    return pd.DataFrame([dict(motion=m, trial=i, success=ok,
                              layout=f'{{"object": [{i + shift}, 0.0]}}')
                         for m, oks in successes.items() for i, ok in enumerate(oks)])


def test_successes_split_by_the_blind_references_layouts() -> None:
    from dava_core.analysis.blind_overlap import TrialMismatchError, split_by_reference

    blind = _trials({"picking": [True] * 4 + [False] * 6})
    # one seed succeeds exactly where the blind does; the other only where it fails
    replay, seeing = _trials({"picking": [True] * 4 + [False] * 6}), _trials(
        {"picking": [False] * 4 + [True] * 6})
    same = split_by_reference(blind, [replay], "picking")
    assert (same["on_solved"], same["solved"], same["on_failed"], same["failed"]) == (4, 4, 0, 6)
    assert same["p_more_on_failed"] == pytest.approx(1.0)
    both = split_by_reference(blind, [replay, seeing], "picking")
    assert (both["on_solved"], both["solved"], both["on_failed"], both["failed"]) == (4, 8, 6, 12)
    assert split_by_reference(blind, [seeing], "picking")["p_more_on_failed"] < 0.01
    with pytest.raises(TrialMismatchError, match="not the reference's layouts"):
        split_by_reference(blind, [_trials({"picking": [True] * 10}, shift=0.5)], "picking")
    with pytest.raises(TrialMismatchError, match="no trials"):
        split_by_reference(blind, [replay], "dragging")


def test_lever_table_says_where_successes_fall_against_the_blind(tracking_uri: str,
                                                                 tmp_path: Path) -> None:
    """From runs that logged eval/trials.csv: per lever and model, the successes on the
    layouts the blind solves and on those it fails, pooled over seeds."""
    client = tr.connect(tracking_uri)
    oks = {"mean_plan": [True] * 3 + [False] * 7,
           ("baseline", 0): [True] * 3 + [False] * 7, ("baseline", 1): [True, False] * 5,
           ("seeing", 0): [False] * 3 + [True] * 7}
    for key, ok in oks.items():
        lever, seed = ("baseline", 0) if key == "mean_plan" else key
        model = "mean_plan" if key == "mean_plan" else "active_layered"
        cell = cells.open_cell(client, "ov", model=model, seed=seed, cfg={"k": str(key)},
                               extra_tags={tr.TAG_LAYOUT_SET: "selection", tr.TAG_LEVER: lever})
        trials = _trials({m: ok for m in tr.MOTIONS})
        path = tmp_path / f"{cell.run_id}" / "trials.csv"
        path.parent.mkdir()
        trials.to_csv(path, index=False)
        client.log_artifact(cell.run_id, str(path), "eval")
        tr.log_metrics(client, cell.run_id, tr.success_metrics(
            {m: (sum(ok), len(ok)) for m in tr.MOTIONS}))
        cells.finish_run(client, cell.run_id)
    out = tmp_path / "reports"
    assert report.main(["--experiment", "ov", "--levers", "--out", str(out),
                        "--tracking-uri", tracking_uri]) == 0
    ov = pd.read_csv(out / "ov-levers" / "blind_overlap.csv")
    pick = ov[ov.motion == "picking"].set_index("lever")
    assert pick.loc["baseline", ["on_solved", "solved", "on_failed", "failed"]].tolist() == \
        [3 + 2, 6, 0 + 3, 14]
    assert pick.loc["seeing", ["on_solved", "solved", "on_failed", "failed"]].tolist() == \
        [0, 3, 7, 7]
    assert set(ov["model"]) == {"active_layered"}  # the blind is the reference, not a row
    md = (out / "ov-levers" / "levers.md").read_text()
    assert "## Where they succeed, against the blind" in md
    assert "| seeing | Active+Layered | picking | 0/3 | 7/7 |" in md

    # the store's only blind, tagged as its own lever, serves a table against another baseline
    assert report.main(["--experiment", "ov", "--levers", "--baseline", "seeing",
                        "--out", str(out), "--tracking-uri", tracking_uri]) == 0
    ov2 = pd.read_csv(out / "ov-levers-vs-seeing" / "blind_overlap.csv")
    pick2 = ov2[ov2.motion == "picking"].set_index("lever")
    assert pick2.loc["seeing", ["on_solved", "on_failed"]].tolist() == [0, 7]


def _used(*rows: dict) -> pd.DataFrame:
    base = {"model": "active_layered", "seed": 0, "run_id": "r", "config_hash": "h",
            "preset": "quick", "sweep": "", "dataset_checksum": "d1", "commit": "B",
            "dirty": False, "source_commit": ""}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_provenance_names_training_commits_and_counts_only_recorded_values() -> None:
    """A blind run that records no preset does not make a table 'mix 2 presets'; evaluations of
    checkpoints trained elsewhere name those commits and warn that the table mixes them."""
    none = pd.DataFrame()
    fits = _used({"seed": 0}, {"seed": 1},
                 {"model": "mean_plan", "preset": "", "dataset_checksum": ""})
    text = "\n".join(report.provenance_lines(fits, none))
    assert "Warning" not in text and "trained at" not in text
    evals = _used({"seed": 0, "source_commit": "A1"}, {"seed": 1, "source_commit": "A2"},
                  {"model": "mean_plan", "preset": ""})
    text = "\n".join(report.provenance_lines(evals, none))
    assert "- Checkpoints trained at: A1, A2, B" in text
    assert "mixes 3 commits (its checkpoints were trained" in text
    assert "mixes 2 presets" not in text and "mixes 2 datasets" not in text
    mixed = _used({"dataset_checksum": "d1"}, {"dataset_checksum": "d2", "seed": 1})
    assert "- **Warning: the table mixes 2 datasets.**" in report.provenance_lines(mixed, none)


def test_provenance_names_the_fits_an_evaluation_run_read() -> None:
    """An ensemble table's runs name their members' run ids (a run's own config where it has
    one); with no learning curve the report says where the curves are."""
    used = _used({"run_id": "e0", "config_hash": "", "source_run": "m0 m1 m2"},
                 {"run_id": "f1", "seed": 1, "source_run": ""},
                 {"run_id": "x", "model": "expert", "config_hash": "", "source_run": ""})
    lines = report.provenance_lines(used, pd.DataFrame())
    assert "  - active_layered seed 0: `e0` (evaluates the checkpoints of `m0`, `m1`, `m2`)" \
        in lines
    assert "  - active_layered seed 1: `f1` (config h)" in lines
    assert "  - expert seed 0: `x` (no config recorded)" in lines
    assert "trained in other runs" in report.no_curve_note(used)
    assert "other runs" not in report.no_curve_note(used.iloc[1:])


def _lever_runs(client, experiment: str, counts: dict[tuple[str, int], tuple[int, ...]],
                model: str = "active_layered") -> None:
    """Finished runs of ``model`` on the selection layouts, one per (lever, seed)."""
    for (lever, seed), ks in counts.items():
        cell = cells.open_cell(client, experiment, model=model, seed=seed,
                               cfg={"lever": lever},
                               extra_tags={tr.TAG_LAYOUT_SET: "selection", tr.TAG_LEVER: lever})
        tr.log_metrics(client, cell.run_id, tr.success_metrics(
            {m: (k, 30) for m, k in zip(tr.MOTIONS, ks, strict=True)}))
        cells.finish_run(client, cell.run_id)


def test_a_lever_is_compared_with_a_recorded_baseline(tracking_uri: str, tmp_path: Path,
                                                      capsys) -> None:
    """--record: a lever table of a store that is gone still gives the baseline's counts; the
    store's own runs of a lever win over the record's, and the rows say where they are from."""
    client = tr.connect(tracking_uri)
    out = tmp_path / "reports"
    _lever_runs(client, "old", {("fp32", 0): (20, 10, 5), ("fp32", 1): (10, 12, 5),
                                ("other", 0): (1, 1, 1)})
    _lever_runs(client, "old", {("baseline", 0): (12, 12, 12)}, model="mean_plan")
    assert report.main(["--experiment", "old", "--levers", "--out", str(out),
                        "--tracking-uri", tracking_uri]) == 0
    record = out / "old-levers" / "levers.csv"
    # a new store (here: another experiment) with the lever only, and its own 'other' runs
    _lever_runs(client, "new", {("faster", 0): (29, 11, 4), ("faster", 1): (28, 12, 6),
                                ("other", 0): (2, 2, 2)})
    _lever_runs(client, "new", {("blind", 0): (29, 29, 29)}, model="mean_plan")
    assert report.main(["--experiment", "new", "--levers", "--baseline", "fp32", "--out",
                        str(out), "--tracking-uri", tracking_uri, "--record", str(record),
                        "--record-levers", "fp32", "other", "baseline"]) == 0
    frame = pd.read_csv(out / "new-levers-vs-fp32" / "levers.csv")
    base = frame[(frame.lever == "fp32") & (frame.motion == "picking")].iloc[0]
    assert (base["per_seed"], base["count"], base["source"]) == ("20/30 10/30", 30, str(record))
    assert len(base["run_ids"].split()) == 2
    lever = frame[(frame.lever == "faster") & (frame.motion == "picking")].iloc[0]
    assert lever["source"] == "store" and lever["vs_baseline"] == "above fp32"  # 57/60 vs 30/60
    # two blinds, neither the baseline lever's: this store's (29/30) is the one compared with,
    # not the record's (12/30)
    assert lever["vs_blind"] == "≈ blind"
    assert frame[(frame.lever == "faster") & (frame.motion == "dragging")].iloc[0][
        "vs_baseline"] == "≈ fp32"  # 23/60 against 22/60
    other = frame[(frame.lever == "other") & (frame.motion == "picking")].iloc[0]
    assert (other["count"], other["source"]) == (2, "store")  # the store's own run, not 1
    md = (out / "new-levers-vs-fp32" / "levers.md").read_text()
    assert "| fp32 (record) | Active+Layered | picking | 0 1 | 20/30 10/30 | 30/60 |" in md
    assert f"an earlier lever table ({record})" in md
    # a table made with a record records the record again, keeping the first source
    again = report.read_records([out / "new-levers-vs-fp32" / "levers.csv"], ["fp32", "faster"])
    assert set(again[again.lever == "fp32"]["source"]) == {str(record)}
    assert set(again[again.lever == "faster"]["source"]) == {
        str(out / "new-levers-vs-fp32" / "levers.csv")}
    # a record git tracks unchanged is named with the commit that wrote it
    repo = tmp_path / "repo"
    repo.mkdir()
    tracked = repo / "levers.csv"
    tracked.write_text(record.read_text())
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(repo)]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "levers.csv"], check=True)
    subprocess.run([*git, "commit", "-qm", "record"], check=True)
    head = subprocess.run([*git, "log", "-1", "--format=%h"], check=True, capture_output=True,
                          text=True).stdout.strip()
    assert set(report.read_records([tracked], ["fp32"])["source"]) == {f"{tracked}@{head}"}
    tracked.write_text(tracked.read_text() + "\n")  # changed since: the path only
    assert set(report.read_records([tracked], ["fp32"])["source"]) == {str(tracked)}
    capsys.readouterr()
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    for extra, needle in (
            (["--record", str(tmp_path / "none.csv")], "cannot read it"),
            (["--record", str(bad)], "not a lever table's levers.csv"),
            (["--record", str(record), "--record-levers", "absent"],
             "no row of lever(s) absent"),
            (["--record-levers", "fp32"], "give --record LEVERS_CSV too")):
        assert report.main(["--experiment", "new", "--levers", "--baseline", "fp32", "--out",
                            str(out), "--tracking-uri", tracking_uri, *extra]) == 2
        assert needle in capsys.readouterr().err, extra
    assert report.main(["--experiment", "new", "--out", str(out), "--tracking-uri",
                        tracking_uri, "--record", str(record)]) == 2
    assert "give --levers too" in capsys.readouterr().err


def test_a_re_evaluated_baseline_shows_the_training_of_the_run_it_evaluated(
        tracking_uri: str, tmp_path: Path) -> None:
    """A lever baseline made by `dava-eval --run-id X --track E --lever B` on the selection
    layouts: its training row is X's (validation loss, fit minutes, threads, the epochs to the
    baseline's loss from X's history), not dashes."""
    client = tr.connect(tracking_uri)
    fits = {}
    for seed in (0, 1):  # the table's fits, on the test layouts, in another experiment
        cell = cells.open_cell(client, "table", model="active_layered", seed=seed,
                               cfg={"torch_threads": 1})
        for step, loss in ((9, 4e-3), (19, 1e-3 * (seed + 1))):
            tr.log_metrics(client, cell.run_id, {tr.VAL_LOSS_JOINT: loss}, step=step)
        tr.log_metrics(client, cell.run_id, {"time/fit_s": 600.0})
        cells.finish_run(client, cell.run_id)
        fits[seed] = cell.run_id
    for seed, source in fits.items():  # their re-evaluations on the selection layouts
        cell = cells.open_cell(client, "lev2", model="active_layered", seed=seed, cfg={},
                               extra_tags={tr.TAG_LAYOUT_SET: "selection",
                                           tr.TAG_LEVER: "target", "dava.source_run": source})
        tr.log_metrics(client, cell.run_id, tr.success_metrics(
            {m: (10, 30) for m in tr.MOTIONS}))
        cells.finish_run(client, cell.run_id)
    out = tmp_path / "reports"
    assert report.main(["--experiment", "lev2", "--levers", "--baseline", "target", "--out",
                        str(out), "--tracking-uri", tracking_uri]) == 0
    md = (out / "lev2-levers-vs-target" / "levers.md").read_text()
    # the median last loss 1.5e-3: seed 0 reached it at epoch 20, seed 1 never
    assert "| target | Active+Layered | 0 1 | 1.00e-03 2.00e-03 | 10 10 | 1 1 |" in md
    assert "| 20 never |" in md

    # the two fits as one ensemble: its row is their mean loss and their fit minutes summed
    ens = client.create_run(client.get_experiment_by_name("lev2").experiment_id, tags={
        tr.TAG_MODEL: "active_layered", tr.TAG_SEED: "0", tr.TAG_LAYOUT_SET: "selection",
        tr.TAG_LEVER: "target_ensemble2", tr.TAG_ENSEMBLE_SEEDS: "0,1",
        tr.TAG_SOURCE_RUN: f"{fits[0]} {fits[1]}"}).info.run_id
    tr.log_metrics(client, ens, tr.success_metrics({m: (20, 30) for m in tr.MOTIONS}))
    client.set_terminated(ens, status="FINISHED")
    assert report.main(["--experiment", "lev2", "--levers", "--baseline", "target", "--out",
                        str(out), "--tracking-uri", tracking_uri]) == 0
    md = (out / "lev2-levers-vs-target" / "levers.md").read_text()
    assert "| target_ensemble2 | Active+Layered | {0,1} | 1.50e-03 | 20 | 1 | - | - |" in md
