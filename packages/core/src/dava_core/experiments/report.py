"""The Table I report: an MLflow experiment's runs -> ``reports/<experiment>/success_rates.*``.

Per (motion, model) cell: k/n of every seed, the mean +- std of k across seeds and the Wilson
95% interval of the pooled rate. Only FINISHED runs with success metrics count; of several
FINISHED runs of one (model, seed) the newest is used. Every other run is listed as excluded.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from mlflow.tracking import MlflowClient

from dava_core.experiments import tracking as tr

COLUMNS: tuple[tuple[str, str], ...] = (
    ("active_layered", "Active+Layered"),
    ("vanilla_fcn", "Vanilla FCN"),
    ("fcn_attention", "FCN Attention"),
    ("active_single", "Active+Single"),
    ("passive_layered", "Passive+Layered"),
    ("passive_single", "Passive+Single"),
    (tr.EXPERT, "Expert"),
)
ROWS: tuple[tuple[str, str], ...] = (
    ("picking", "Picking (close object)"),
    ("dragging", "Dragging (distant object)"),
    ("consecutive", "Consecutive"),
)
# Hiruma et al., RA-L 2022, Table I: successes out of PAPER_TRIALS.
PAPER_TRIALS = 30
PAPER: dict[str, dict[str, int]] = {
    "picking": dict(active_layered=27, vanilla_fcn=0, fcn_attention=3, active_single=0,
                    passive_layered=0, passive_single=0),
    "dragging": dict(active_layered=30, vanilla_fcn=20, fcn_attention=22, active_single=22,
                     passive_layered=15, passive_single=9),
    "consecutive": dict(active_layered=26, vanilla_fcn=0, fcn_attention=3, active_single=0,
                        passive_layered=0, passive_single=0),
}
Z95 = 1.959963984540054
EMPTY = "—"


class ReportError(RuntimeError):
    """The report cannot be built; the message says why and what exists instead."""


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate with ``k`` successes in ``n`` trials."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class Cell:
    """One (motion, model) cell: success counts and trial counts, one entry per seed."""

    counts: tuple[int, ...]
    trials: tuple[int, ...]

    @property
    def mean(self) -> float:
        return statistics.fmean(self.counts)

    @property
    def std(self) -> float | None:
        return statistics.stdev(self.counts) if len(self.counts) > 1 else None

    @property
    def wilson(self) -> tuple[float, float]:
        """Interval of the rate pooled over seeds (trials treated as independent)."""
        return wilson_interval(sum(self.counts), sum(self.trials))

    def parts(self) -> list[str]:
        """Per-seed k/n, then mean +- std (several seeds), then the interval in percent."""
        out = [" ".join(f"{k}/{n}" for k, n in zip(self.counts, self.trials, strict=True))]
        if self.std is not None:
            out.append(f"{self.mean:.1f} ± {self.std:.1f}")
        lo, hi = self.wilson
        out.append(f"[{100 * lo:.0f}, {100 * hi:.0f}]%")
        return out


# --- reading MLflow ---------------------------------------------------------------------------


def _experiment(client: MlflowClient, name: str) -> str:
    exp = client.get_experiment_by_name(name)
    names = sorted(e.name for e in client.search_experiments())
    listing = ", ".join(names) if names else "(none)"
    if exp is None:
        raise ReportError(f"no experiment {name!r} at {client.tracking_uri}; existing "
                          f"experiments: {listing}")
    return exp.experiment_id


def load_runs(client: MlflowClient, experiment: str) -> pd.DataFrame:
    """One row per run of ``experiment``: id, name, status, the dava tags, the latest value
    of every metric (one column each) and the start time."""
    exp_id = _experiment(client, experiment)
    rows: list[dict[str, object]] = []
    token: str | None = None
    while True:
        page = client.search_runs([exp_id], max_results=1000, page_token=token)
        for run in page:
            t = run.data.tags
            seed = t.get(tr.TAG_SEED, "")
            rows.append({
                "run_id": run.info.run_id,
                "run_name": run.info.run_name,
                "status": run.info.status,
                "start_time": run.info.start_time,
                "model": t.get(tr.TAG_MODEL, ""),
                "seed": int(seed) if seed.lstrip("-").isdigit() else None,
                "config_hash": t.get(tr.TAG_CONFIG_HASH, ""),
                "preset": t.get(tr.TAG_PRESET, ""),
                "sweep": t.get(tr.TAG_SWEEP, ""),
                "dataset_checksum": t.get(tr.TAG_DATASET_CHECKSUM, ""),
                "commit": t.get(tr.TAG_GIT_COMMIT, ""),
                "dirty": t.get(tr.TAG_GIT_DIRTY, "") == "true",
                "error": t.get(tr.TAG_ERROR, ""),
                **run.data.metrics,
            })
        token = page.token
        if not token:
            break
    if not rows:
        names = ", ".join(sorted(e.name for e in client.search_experiments())) or "(none)"
        raise ReportError(f"experiment {experiment!r} at {client.tracking_uri} has no runs; "
                          f"existing experiments: {names}")
    return pd.DataFrame(rows)


def _has_success(row: pd.Series) -> bool:
    return any(
        tr.success_metric(m, "count") in row and pd.notna(row[tr.success_metric(m, "count")])
        for m, _ in ROWS
    )


def select_runs(runs: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Split runs into those the table uses and the excluded ones (with a ``reason``)."""
    known = {m for m, _ in COLUMNS}
    reasons: dict[str, str] = {}
    for _, r in runs.iterrows():
        if r["status"] != "FINISHED":
            reasons[r["run_id"]] = f"status {r['status']}"
        elif r["model"] not in known:
            reasons[r["run_id"]] = f"unknown model {r['model']!r}"
        elif not _has_success(r):
            reasons[r["run_id"]] = "no success metrics"
    ok = runs[~runs["run_id"].isin(reasons)].copy()
    ok["seed_key"] = ok["seed"].fillna(-1)
    ok = ok.sort_values("start_time", ascending=False)
    newest = ok.drop_duplicates(["model", "seed_key"], keep="first")
    for _, r in ok[~ok["run_id"].isin(newest["run_id"])].iterrows():
        reasons[r["run_id"]] = "superseded by a newer FINISHED run of the same model and seed"
    excluded = runs[runs["run_id"].isin(reasons)].copy()
    excluded["reason"] = excluded["run_id"].map(reasons)
    order = {m: i for i, (m, _) in enumerate(COLUMNS)}
    used = newest.drop(columns="seed_key").assign(_o=newest["model"].map(order))
    used = used.sort_values(["_o", "seed"]).drop(columns="_o").reset_index(drop=True)
    return used, excluded.sort_values("start_time").reset_index(drop=True)


def build_cells(used: pd.DataFrame) -> dict[str, dict[str, Cell | None]]:
    """``{motion: {model: Cell or None}}`` from the used runs."""
    table: dict[str, dict[str, Cell | None]] = {}
    for motion, _ in ROWS:
        kc, nc = tr.success_metric(motion, "count"), tr.success_metric(motion, "trials")
        table[motion] = {}
        for model, _ in COLUMNS:
            sub = used[used["model"] == model]
            if kc in sub and nc in sub:
                sub = sub[sub[kc].notna() & sub[nc].notna()]
            else:
                sub = sub.iloc[0:0]
            table[motion][model] = (
                Cell(tuple(int(round(v)) for v in sub[kc]), tuple(int(round(v)) for v in sub[nc]))
                if len(sub) else None
            )
    return table


def per_seed_frame(used: pd.DataFrame) -> pd.DataFrame:
    """Tidy numbers: one row per (motion, model, seed) with count, trials, rate, interval."""
    rows = []
    for _, r in used.iterrows():
        for motion, _ in ROWS:
            kc, nc = tr.success_metric(motion, "count"), tr.success_metric(motion, "trials")
            if kc not in r or pd.isna(r.get(kc)) or pd.isna(r.get(nc)):
                continue
            k, n = int(round(r[kc])), int(round(r[nc]))
            lo, hi = wilson_interval(k, n)
            rows.append(dict(motion=motion, model=r["model"], seed=r["seed"], run_id=r["run_id"],
                             count=k, trials=n, rate=k / n if n else math.nan,
                             wilson_low=lo, wilson_high=hi))
    return pd.DataFrame(rows)


# --- rendering --------------------------------------------------------------------------------


def table_frame(cells: dict[str, dict[str, Cell | None]], sep: str) -> pd.DataFrame:
    """Table I layout: motions as rows, models as columns, cell parts joined by ``sep``."""
    data = {
        label: [sep.join(c.parts()) if (c := cells[m][model]) else EMPTY for m, _ in ROWS]
        for model, label in COLUMNS
    }
    return pd.DataFrame(data, index=pd.Index([label for _, label in ROWS], name="Motion Type"))


def paper_frame(cells: dict[str, dict[str, Cell | None]]) -> pd.DataFrame:
    """The paper's k/30 beside our mean k/n for each of the six models."""
    data = {}
    for model, label in COLUMNS:
        if model == tr.EXPERT:
            continue
        col = []
        for motion, _ in ROWS:
            c = cells[motion][model]
            ours = f"{c.mean:.1f}/{c.trials[0]}" if c and len(set(c.trials)) == 1 else (
                f"{100 * sum(c.counts) / sum(c.trials):.0f}%" if c else EMPTY)
            col.append(f"{PAPER[motion][model]}/{PAPER_TRIALS} vs {ours}")
        data[label] = col
    return pd.DataFrame(data, index=pd.Index([label for _, label in ROWS], name="paper vs ours"))


def _md_table(df: pd.DataFrame) -> str:
    head = [df.index.name or "", *df.columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for idx, row in df.iterrows():
        lines.append("| " + " | ".join([str(idx), *map(str, row)]) + " |")
    return "\n".join(lines)


def _tex_escape(s: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"),
                 ("#", r"\#"), ("±", r"$\pm$"), ("—", "--"), ("[", "{[}"), ("]", "{]}")):
        s = s.replace(a, b)
    return s


def _tex_table(df: pd.DataFrame, caption: str) -> str:
    cols = "l|" + "c" * len(df.columns)
    out = [r"\begin{table*}", r"  \centering", f"  \\caption{{{_tex_escape(caption)}}}",
           f"  \\begin{{tabular}}{{{cols}}} \\hline",
           "    " + " & ".join(_tex_escape(c) for c in [df.index.name or "", *df.columns])
           + r" \\ \hline"]
    for idx, row in df.iterrows():
        cells = [_tex_escape(str(idx))] + [
            r"\shortstack{" + r" \\ ".join(_tex_escape(p) for p in str(v).split("\n")) + "}"
            for v in row
        ]
        out.append("    " + " & ".join(cells) + r" \\")
    out += [r"    \hline", r"  \end{tabular}", r"\end{table*}"]
    return "\n".join(out)


def provenance_lines(used: pd.DataFrame, excluded: pd.DataFrame) -> list[str]:
    """Markdown bullet lines: commits, checksums, presets, run ids, excluded runs."""

    def uniq(col: str) -> list[str]:
        return sorted({str(v) for v in used[col] if str(v)}) or ["(none recorded)"]

    commits = sorted({f"{r.commit}{' (dirty)' if r.dirty else ''}" for r in used.itertuples()
                      if r.commit}) or ["(none recorded)"]
    lines = [
        f"- Commit(s): {', '.join(commits)}",
        f"- Dataset checksum(s): {', '.join(uniq('dataset_checksum'))}",
        f"- Preset(s): {', '.join(uniq('preset'))}; sweep(s): {', '.join(uniq('sweep'))}",
    ]
    for col, what in (("commit", "commits"), ("dataset_checksum", "datasets"),
                      ("preset", "presets")):
        if used[col].nunique() > 1:
            lines.append(f"- **Warning: the table mixes {used[col].nunique()} {what}.**")
    lines.append("- Runs used:")
    for r in used.itertuples():
        lines.append(f"  - {r.model} seed {r.seed}: `{r.run_id}` (config {r.config_hash})")
    if len(excluded):
        lines.append("- Runs excluded:")
        for r in excluded.itertuples():
            err = f" — {r.error.splitlines()[0]}" if r.error else ""
            lines.append(f"  - {r.run_name} `{r.run_id}`: {r.reason}{err}")
    else:
        lines.append("- Runs excluded: none")
    return lines


PROBE_METRIC = "attention/object_r2"


def _history(client: MlflowClient, run_id: str, key: str) -> list:
    """A run's logged values of ``key``, in step order."""
    return sorted(client.get_metric_history(run_id, key), key=lambda m: m.step)


def plot_learning_curves(client: MlflowClient, used: pd.DataFrame, path: Path,
                         metric: str = tr.VAL_LOSS_JOINT) -> bool:
    """Left: ``metric`` against epoch; then the attention probe's bottle R^2
    (``attention/object_r2``, :mod:`dava_core.analysis.attention_targets`: 0 = the heads cannot tell
    where the bottle is, solid) and the onset probe (``choice/onset_r2``,
    :mod:`dava_core.analysis.motion_choice`: <= 0 = the same start whatever the layout, dashed);
    then the grasp-precision probe (``precision/grasp_tip_cm``,
    :mod:`dava_core.analysis.grasp_precision`: how far the predicted command puts the gripper
    from the demonstrated grasp, against the 2 cm the bottle allows); then one panel per motion
    with the closed-loop success curve (``val_success/<motion>/rate``,
    :mod:`dava_core.evaluation.success_curve`) where runs logged it. One colour per model, one
    line per seed. False (and no file) when nothing was logged."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dava_core.analysis.grasp_precision import GRASP_TIP_METRIC, GRASP_TOLERANCE_CM
    from dava_core.analysis.motion_choice import ONSET_METRIC
    from dava_core.evaluation.success_curve import success_curve_metric

    motions = [m for m, _ in ROWS]
    fig, axes = plt.subplots(1, 3 + len(motions), figsize=(12.2 + 3.6 * len(motions), 4.2))
    probe_ax, precision_ax, axes = axes[1], axes[2], [axes[0], *axes[3:]]
    labels = dict(COLUMNS)
    drawn, curves, probed, precise = False, False, False, False
    values: list[float] = []
    for i, model in enumerate(m for m, _ in COLUMNS if m != tr.EXPERT):
        first = True
        for r in used[used["model"] == model].itertuples():
            hist = _history(client, r.run_id, metric)
            if hist:
                values += [m.value for m in hist]
                axes[0].plot([m.step for m in hist], [m.value for m in hist], color=f"C{i}",
                             alpha=0.8, label=labels[model] if first else None)
                first, drawn = False, True
            for key, style in ((PROBE_METRIC, ".-"), (ONSET_METRIC, ".--")):
                h = _history(client, r.run_id, key)
                if h:
                    # the onset R^2 is unbounded below; clipped at -0.05 to share the axis
                    probe_ax.plot([m.step + 1 for m in h], [max(m.value, -0.05) for m in h],
                                  style, ms=3, color=f"C{i}", alpha=0.8)
                    probed = True
            h = _history(client, r.run_id, GRASP_TIP_METRIC)
            if h:
                precision_ax.plot([m.step + 1 for m in h], [m.value for m in h], ".-", ms=3,
                                  color=f"C{i}", alpha=0.8)
                precise = True
            for ax, motion in zip(axes[1:], motions, strict=True):
                h = _history(client, r.run_id, success_curve_metric(motion))
                if h:
                    ax.plot([m.step + 1 for m in h], [m.value for m in h], "o-", ms=3,
                            color=f"C{i}", alpha=0.8)
                    curves = True
    if drawn:
        axes[0].set_xlabel("epoch")
        axes[0].set_ylabel(metric)
        if min(values) > 0:
            axes[0].set_yscale("log")
        axes[0].set_title("Validation joint loss (one line per seed)")
        axes[0].legend(fontsize=8)
        probe_ax.set_title("Probes: bottle R$^2$ from the heads (solid),\n"
                           "onset R$^2$: the start follows the layout (dashed)", fontsize=9)
        probe_ax.set_xlabel("epoch")
        probe_ax.set_ylim(-0.05, 1.05)
        precision_ax.set_title("Grasp precision: predicted vs demonstrated\n"
                               "gripper tip at the grasps, validation [cm]", fontsize=9)
        precision_ax.set_xlabel("epoch")
        precision_ax.axhline(GRASP_TOLERANCE_CM, color="k", lw=0.8, ls=":")
        precision_ax.set_ylim(bottom=0)
        if not precise:
            precision_ax.text(0.5, 0.5, "no precision probe logged\n"
                              "(eval.attention_probe_every_n_epochs=0)", ha="center",
                              va="center", transform=precision_ax.transAxes, fontsize=8)
        if not probed:
            probe_ax.text(0.5, 0.5, "no attention probe logged\n"
                          "(eval.attention_probe_every_n_epochs=0)", ha="center", va="center",
                          transform=probe_ax.transAxes, fontsize=8)
        for ax, (_, label) in zip(axes[1:], ROWS, strict=True):
            ax.set_title(f"{label.split(' (')[0]}: val success", fontsize=10)
            ax.set_xlabel("epoch")
            ax.set_ylim(-0.05, 1.05)
            if not curves:
                ax.text(0.5, 0.5, "no success curve logged\n(eval.curve_every_n_epochs=0)",
                        ha="center", va="center", transform=ax.transAxes, fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


def failure_frame(used: pd.DataFrame) -> pd.DataFrame:
    """Failure reasons per (motion, model): ``reason count, ...`` summed over seeds, from the
    runs' ``failure/<motion>/<reason>`` metrics; "—" where nothing failed or nothing ran."""
    from dava_core.evaluation.results import FAILURE_PREFIX

    data = {}
    for model, label in COLUMNS:
        sub = used[used["model"] == model]
        col = []
        for motion, _ in ROWS:
            prefix = f"{FAILURE_PREFIX}/{motion}/"
            counts = {c[len(prefix):]: int(round(sub[c].fillna(0).sum()))
                      for c in sub.columns if c.startswith(prefix)}
            parts = [f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1]) if v]
            col.append(", ".join(parts) if parts else EMPTY)
        data[label] = col
    return pd.DataFrame(data, index=pd.Index([label for _, label in ROWS],
                                             name="failure reasons"))


@dataclass(frozen=True)
class ReportFiles:
    """What :func:`write_report` wrote."""

    md: Path
    csv: Path
    tex: Path
    per_seed_csv: Path
    figure: Path | None


def write_report(client: MlflowClient, experiment: str, out: Path) -> ReportFiles:
    """Build every file of the report for ``experiment`` under ``out/<experiment>/``."""
    runs = load_runs(client, experiment)
    used, excluded = select_runs(runs)
    cells = build_cells(used)
    folder = Path(out) / tr._slug(experiment)
    folder.mkdir(parents=True, exist_ok=True)
    files = ReportFiles(folder / "success_rates.md", folder / "success_rates.csv",
                        folder / "success_rates.tex", folder / "success_rates_per_seed.csv", None)

    table_frame(cells, "; ").to_csv(files.csv)
    per_seed_frame(used).to_csv(files.per_seed_csv, index=False)
    caption = (f"Motion success rate, experiment {experiment}: k/n per seed, mean ± std of k "
               "over seeds, Wilson 95% interval of the pooled rate")
    files.tex.write_text(_tex_table(table_frame(cells, "\n"), caption) + "\n\n"
                         + _tex_table(paper_frame(cells), "Paper (Hiruma et al. 2022) vs ours")
                         + "\n")
    figure = folder / "learning_curves.png"
    has_fig = plot_learning_curves(client, used, figure)
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    md = [
        f"# Motion success rate — experiment `{experiment}`", "",
        f"Generated {stamp} by `dava-report` from {client.tracking_uri}. Each cell: k/n per "
        "seed; mean ± std of k over seeds (with several seeds); Wilson 95% interval of the "
        "rate pooled over seeds.", "",
        _md_table(table_frame(cells, "<br>")), "",
        "## Paper (Hiruma et al., RA-L 2022, Table I) vs ours (mean over seeds)", "",
        _md_table(paper_frame(cells)), "",
        "## Failure reasons (trials, summed over seeds)", "",
        _md_table(failure_frame(used)), "",
        "## Learning and success curves", "",
        "Validation joint loss per epoch and, where the runs logged it, the closed-loop "
        "success rate at validation layouts during training (`eval.curve_every_n_epochs`).", "",
        "![learning curves](learning_curves.png)" if has_fig
        else f"No run logged `{tr.VAL_LOSS_JOINT}`.", "",
        "## Provenance", "", *provenance_lines(used, excluded), "",
    ]
    files.md.write_text("\n".join(md))
    return ReportFiles(files.md, files.csv, files.tex, files.per_seed_csv,
                       figure if has_fig else None)


def main(argv: Sequence[str] | None = None) -> int:
    """``dava-report --experiment NAME [--out reports/] [--tracking-uri URI]``."""
    parser = argparse.ArgumentParser(prog="dava-report", description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", required=True, help="MLflow experiment name")
    parser.add_argument("--out", type=Path, default=None,
                        help="report root (default: <repo>/reports)")
    parser.add_argument("--tracking-uri", default=None,
                        help="default: $MLFLOW_TRACKING_URI, else sqlite under the repo")
    args = parser.parse_args(argv)
    try:
        client = tr.connect(args.tracking_uri)
        files = write_report(client, args.experiment, args.out or tr.repo_root() / "reports")
    except (ReportError, tr.TrackingError) as exc:
        print(f"dava-report: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-report: wrote {files.md.parent}/success_rates.{{md,csv,tex}}"
          + (f" and {files.figure.name}" if files.figure else ""))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
