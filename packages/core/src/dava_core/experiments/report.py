"""The Table I report: an MLflow experiment's runs -> ``reports/<experiment>/success_rates.*``.

Per (motion, model) cell: k/n of every seed, the mean +- std of k across seeds and the Wilson
95% interval of the pooled rate. Only FINISHED runs with success metrics, evaluated on the
report's layout set (``--layout-set``, default ``test``), count; of several FINISHED runs of one
(model, seed) the newest is used. Every other run is listed as excluded.

Every model cell also says what it beats (``comparisons.csv`` and the report's "What each cell
beats"): a one-sided Fisher exact test (``scipy.stats.fisher_exact``) of its counts pooled over
seeds against the blind reference (the mean plan, :mod:`dava_core.evaluation.mean_plan`; one
seed's trials, since it replays the same plan at every seed) and against Active+Layered, with
the difference of the rates and its 95% Newcombe (hybrid Wilson) interval.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import math
import statistics
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import pandas as pd
from mlflow.tracking import MlflowClient

from dava_core.analysis.probe_names import OBJECT_R2
from dava_core.experiments import tracking as tr


def columns() -> tuple[tuple[str, str], ...]:
    """``(model, label)`` of the table's columns: the registered Table I models in their order
    (dava_core.models.registry), then the two references."""
    from dava_core.models.registry import model_info, table_models

    return (*((m, model_info(m).label) for m in table_models()),
            *tr.REFERENCE_LABELS.items())

REFERENCES = tr.REFERENCES  # evaluated, never trained
PROPOSED = "active_layered"  # the paper's model: every other is compared with it
ALPHA = 0.05  # the comparisons' significance level (one-sided)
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
                # an evaluation of another run's checkpoint: where that was trained
                "source_commit": t.get(tr.TAG_SOURCE_COMMIT, ""),
                "source_run": t.get(tr.TAG_SOURCE_RUN, ""),
                "error": t.get(tr.TAG_ERROR, ""),
                # runs from before the tag existed were evaluated on the test layouts
                "layout_set": t.get(tr.TAG_LAYOUT_SET, "test"),
                "lever": t.get(tr.TAG_LEVER, ""),
                "ensemble_seeds": t.get(tr.TAG_ENSEMBLE_SEEDS, ""),
                # the fit depends on it (the order of the convolutions' sums): docs/models.md
                "torch_threads": run.data.params.get("torch_threads", ""),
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


def select_runs(runs: pd.DataFrame, layout_set: str = "test"
                ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Split runs into those the table uses and the excluded ones (with a ``reason``): only
    runs evaluated on ``layout_set`` are used."""
    known = {m for m, _ in columns()}
    reasons: dict[str, str] = {}
    sets = runs["layout_set"] if "layout_set" in runs else pd.Series("test", index=runs.index)
    for (_, r), evaluated_on in zip(runs.iterrows(), sets, strict=True):
        if r["status"] != "FINISHED":
            reasons[r["run_id"]] = f"status {r['status']}"
        elif evaluated_on != layout_set:
            reasons[r["run_id"]] = (f"evaluated on the {evaluated_on} layouts, not the "
                                    f"{layout_set} layouts this report shows")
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
    order = {m: i for i, (m, _) in enumerate(columns())}
    used = newest.drop(columns="seed_key").assign(_o=newest["model"].map(order))
    used = used.sort_values(["_o", "seed"]).drop(columns="_o").reset_index(drop=True)
    return used, excluded.sort_values("start_time").reset_index(drop=True)


def build_cells(used: pd.DataFrame) -> dict[str, dict[str, Cell | None]]:
    """``{motion: {model: Cell or None}}`` from the used runs."""
    table: dict[str, dict[str, Cell | None]] = {}
    for motion, _ in ROWS:
        kc, nc = tr.success_metric(motion, "count"), tr.success_metric(motion, "trials")
        table[motion] = {}
        for model, _ in columns():
            sub = used[used["model"] == model]
            if kc in sub and nc in sub:
                sub = sub[sub[kc].notna() & sub[nc].notna()]
            else:
                sub = sub.iloc[0:0]
            ks = tuple(int(round(v)) for v in sub[kc])
            ns = tuple(int(round(v)) for v in sub[nc])
            if model in REFERENCES and len(set(zip(ks, ns, strict=True))) == 1:
                # a reference replays the same trials at every seed: one seed's counts, not
                # the same trials counted again (which would narrow its interval)
                ks, ns = ks[:1], ns[:1]
            table[motion][model] = Cell(ks, ns) if len(sub) else None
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


# --- comparisons ------------------------------------------------------------------------------


def one_sided_p(k1: int, n1: int, k2: int, n2: int) -> float:
    """P-value of "rate 1 > rate 2": one-sided Fisher exact test on the 2x2 table of counts."""
    from scipy.stats import fisher_exact

    return float(fisher_exact([[k1, n1 - k1], [k2, n2 - k2]], alternative="greater").pvalue)


def newcombe_interval(k1: int, n1: int, k2: int, n2: int, z: float = Z95
                      ) -> tuple[float, float]:
    """95% interval of rate 1 - rate 2 (Newcombe's hybrid score method, from the two Wilson
    intervals; Newcombe 1998, method 10)."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1, z)
    l2, u2 = wilson_interval(k2, n2, z)
    d = p1 - p2
    return (d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
            d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2))


def reference_counts(cell: Cell | None) -> tuple[int, int] | None:
    """A reference cell's (k, n) for the comparisons: its first seed's, since a reference
    replays the same trials at every seed (pooling them would count each trial again;
    :func:`build_cells` keeps one seed where they agree)."""
    return (cell.counts[0], cell.trials[0]) if cell else None


def _verdict(p_above: float, p_below: float, what: str) -> str:
    if p_above < ALPHA:
        return f"above {what}"
    if p_below < ALPHA:
        return f"below {what}"
    return f"≈ {what}"  # indistinguishable at ALPHA (one-sided, either way)


def one_sided_tests(k: int, n: int, k2: int, n2: int, label: str) -> tuple[float, float, str]:
    """k/n against k2/n2: (p that the rate is higher, p that it is lower, both one-sided
    Fisher, and the verdict ``above <label>``, ``below <label>`` or ``≈ <label>``)."""
    pa, pb = one_sided_p(k, n, k2, n2), one_sided_p(k2, n2, k, n)
    return pa, pb, _verdict(pa, pb, label)


def versus(k: int, n: int, k2: int, n2: int, key: str, label: str) -> dict[str, object]:
    """Rate k/n against k2/n2 as columns suffixed ``key``: ``diff_vs_<key>`` with its Newcombe
    interval (``_low``, ``_high``), ``p_above_<key>`` / ``p_below_<key>`` (one-sided Fisher)
    and the verdict ``vs_<key>`` (:func:`one_sided_tests`)."""
    lo, hi = newcombe_interval(k, n, k2, n2)
    pa, pb, verdict = one_sided_tests(k, n, k2, n2, label)
    return {f"diff_vs_{key}": k / n - k2 / n2, f"diff_vs_{key}_low": lo,
            f"diff_vs_{key}_high": hi, f"p_above_{key}": pa, f"p_below_{key}": pb,
            f"vs_{key}": verdict}


def comparison_frame(cells: dict[str, dict[str, Cell | None]]) -> pd.DataFrame:
    """One row per (motion, model) with counts pooled over seeds: against the blind reference
    (``p_above_blind``: one-sided Fisher p of "the model's rate is higher"; ``p_below_blind``
    the other way; the difference and its Newcombe interval) and against Active+Layered
    (``p_below_al``: p of "Active+Layered's rate is higher"), and the verdicts (``above``,
    ``below``, ``≈`` = indistinguishable at one-sided p < 0.05)."""
    rows = []
    for motion, _ in ROWS:
        blind = reference_counts(cells[motion].get(tr.MEAN_PLAN))
        al = cells[motion].get(PROPOSED)
        for model, _ in columns():
            c = cells[motion][model]
            if model in REFERENCES or c is None:
                continue
            k, n = sum(c.counts), sum(c.trials)
            row: dict[str, object] = dict(motion=motion, model=model, seeds=len(c.counts),
                                          count=k, trials=n, rate=k / n)
            if blind is not None:
                kb, nb = blind
                row.update(blind_count=kb, blind_trials=nb,
                           **versus(k, n, kb, nb, "blind", "blind"))
            if al is not None and model != PROPOSED:
                row.update(versus(k, n, sum(al.counts), sum(al.trials), "al", "A+L"))
            rows.append(row)
    return pd.DataFrame(rows)


def verdict_frame(comparisons: pd.DataFrame) -> pd.DataFrame:
    """Table I's layout of the verdicts: per cell ``above blind (p 0.003); below A+L (...)``."""
    data: dict[str, list[str]] = {}
    for model, label in columns():
        if model in REFERENCES:
            continue
        col = []
        for motion, _ in ROWS:
            sel = comparisons[(comparisons["motion"] == motion)
                              & (comparisons["model"] == model)] if len(comparisons) else []
            if not len(sel):
                col.append(EMPTY)
                continue
            r = sel.iloc[0]
            parts = []
            for key, p_hi, p_lo in (("vs_blind", "p_above_blind", "p_below_blind"),
                                    ("vs_al", "p_above_al", "p_below_al")):
                v = r.get(key)
                if isinstance(v, str):
                    p = r[p_hi] if v.startswith("above") else r[p_lo] if v.startswith(
                        "below") else min(r[p_hi], r[p_lo])
                    parts.append(f"{v} (p {p:.3g})")
            col.append("; ".join(parts) or EMPTY)
        data[label] = col
    return pd.DataFrame(data, index=pd.Index([lab for _, lab in ROWS], name="beats?"))


# --- rendering --------------------------------------------------------------------------------


def table_frame(cells: dict[str, dict[str, Cell | None]], sep: str) -> pd.DataFrame:
    """Table I layout: motions as rows, models as columns, cell parts joined by ``sep``."""
    data = {
        label: [sep.join(c.parts()) if (c := cells[m][model]) else EMPTY for m, _ in ROWS]
        for model, label in columns()
    }
    return pd.DataFrame(data, index=pd.Index([label for _, label in ROWS], name="Motion Type"))


def paper_frame(cells: dict[str, dict[str, Cell | None]]) -> pd.DataFrame:
    """The paper's k/30 beside our mean k/n for each of the six models."""
    data = {}
    for model, label in columns():
        if model == tr.EXPERT:
            continue
        col = []
        for motion, _ in ROWS:
            c = cells[motion][model]
            ours = f"{c.mean:.1f}/{c.trials[0]}" if c and len(set(c.trials)) == 1 else (
                f"{100 * sum(c.counts) / sum(c.trials):.0f}%" if c else EMPTY)
            paper = (f"{PAPER[motion][model]}/{PAPER_TRIALS}" if model in PAPER[motion]
                     else "not run")  # the paper has no blind reference
            col.append(f"{paper} vs {ours}")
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


def no_curve_note(used: pd.DataFrame) -> str:
    """What the report says where no run logged a learning curve: evaluations of checkpoints
    trained elsewhere (an ensemble table) have theirs in the source runs."""
    sources = used.get("source_run", pd.Series(dtype=str)).astype(str)
    if (sources != "").any():
        return (f"No run logged `{tr.VAL_LOSS_JOINT}`: the model cells evaluate checkpoints "
                "trained in other runs (Provenance names them), whose learning curves are in "
                "those runs and their table's report.")
    return f"No run logged `{tr.VAL_LOSS_JOINT}`."


def training_commits(used: pd.DataFrame) -> list[str]:
    """The commits the runs' checkpoints were trained at, sorted: a tracked evaluation's
    ``source_commit`` (those of its checkpoints), a fit's own ``commit``."""
    return sorted({c for r in used.itertuples()
                   for c in str(getattr(r, "source_commit", "") or r.commit).split() if c})


def provenance_lines(used: pd.DataFrame, excluded: pd.DataFrame) -> list[str]:
    """Markdown bullet lines: commits, checksums, presets, run ids, excluded runs."""

    def values(col: str) -> list[str]:
        """The distinct recorded values of ``col`` (a run that records none is not one)."""
        return sorted({str(v) for v in used.get(col, pd.Series(dtype=str)) if str(v)})

    def uniq(col: str) -> list[str]:
        return values(col) or ["(none recorded)"]

    commits = sorted({f"{r.commit}{' (dirty)' if r.dirty else ''}" for r in used.itertuples()
                      if r.commit}) or ["(none recorded)"]
    trained = training_commits(used)
    lines = [
        f"- Commit(s): {', '.join(commits)}",
        f"- Dataset checksum(s): {', '.join(uniq('dataset_checksum'))}",
        f"- Preset(s): {', '.join(uniq('preset'))}; sweep(s): {', '.join(uniq('sweep'))}",
    ]
    if trained and trained != values("commit"):
        lines.append(f"- Checkpoints trained at: {', '.join(trained)}")
    for col, what in (("commit", "commits"), ("dataset_checksum", "datasets"),
                      ("preset", "presets")):
        if len(values(col)) > 1:
            lines.append(f"- **Warning: the table mixes {len(values(col))} {what}.**")
    both = set(trained) | set(values("commit"))
    if len(values("commit")) <= 1 < len(both):
        lines.append(f"- **Warning: the table mixes {len(both)} commits (its checkpoints were "
                     "trained at other commits than they were evaluated at).**")
    lines.append("- Runs used:")
    for r in used.itertuples():
        sources = str(getattr(r, "source_run", "") or "").split()
        what = (f"evaluates the checkpoint{'s' if len(sources) > 1 else ''} of "
                f"{', '.join(f'`{x}`' for x in sources)}" if sources
                else f"config {r.config_hash}" if r.config_hash else "no config recorded")
        lines.append(f"  - {r.model} seed {r.seed}: `{r.run_id}` ({what})")
    if len(excluded):
        lines.append("- Runs excluded:")
        for r in excluded.itertuples():
            err = f" — {r.error.splitlines()[0]}" if r.error else ""
            lines.append(f"  - {r.run_name} `{r.run_id}`: {r.reason}{err}")
    else:
        lines.append("- Runs excluded: none")
    return lines


PROBE_METRIC = OBJECT_R2  # the attention probe's bottle R^2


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
    labels = dict(columns())
    drawn, curves, probed, precise = False, False, False, False
    values: list[float] = []
    for i, model in enumerate(m for m, _ in columns() if m not in REFERENCES):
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
    for model, label in columns():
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
    comparisons_csv: Path


def write_report(client: MlflowClient, experiment: str, out: Path,
                 layout_set: str = "test") -> ReportFiles:
    """Build every file of the report for ``experiment`` under ``out/<experiment>/`` from its
    runs evaluated on ``layout_set`` (``selection`` reports go to ``<experiment>-selection/``,
    so that they never overwrite a committed test table)."""
    runs = load_runs(client, experiment)
    used, excluded = select_runs(runs, layout_set)
    if used.empty:
        raise ReportError(f"experiment {experiment!r} has no FINISHED run with success metrics "
                          f"on the {layout_set} layouts; its runs: "
                          + "; ".join(f"{r.run_name} ({r.reason})"
                                      for r in excluded.head(5).itertuples()))
    cells = build_cells(used)
    slug = tr._slug(experiment) + ("" if layout_set == "test" else f"-{layout_set}")
    folder = Path(out) / slug
    folder.mkdir(parents=True, exist_ok=True)
    files = ReportFiles(folder / "success_rates.md", folder / "success_rates.csv",
                        folder / "success_rates.tex", folder / "success_rates_per_seed.csv", None,
                        folder / "comparisons.csv")

    comparisons = comparison_frame(cells)
    table_frame(cells, "; ").to_csv(files.csv)
    per_seed_frame(used).to_csv(files.per_seed_csv, index=False)
    comparisons.to_csv(files.comparisons_csv, index=False)
    caption = (f"Motion success rate, experiment {experiment} ({layout_set} layouts): k/n per "
               "seed, mean ± std of k over seeds, Wilson 95% interval of the pooled rate")
    files.tex.write_text(_tex_table(table_frame(cells, "\n"), caption) + "\n\n"
                         + _tex_table(verdict_frame(comparisons),
                                      "What each cell beats (one-sided Fisher exact, pooled "
                                      "over seeds)") + "\n\n"
                         + _tex_table(paper_frame(cells), "Paper (Hiruma et al. 2022) vs ours")
                         + "\n")
    figure = folder / "learning_curves.png"
    has_fig = plot_learning_curves(client, used, figure)
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    md = [
        f"# Motion success rate — experiment `{experiment}`, {layout_set} layouts", "",
        f"Generated {stamp} by `dava-report` from {tr.store_label(client.tracking_uri)}. Each "
        "cell: k/n per seed; mean ± std of k over seeds (with several seeds); Wilson 95% "
        "interval of the rate pooled over seeds. The blind reference replays each motion's mean "
        "training command sequence open loop (told the motion, seeing nothing).", "",
        _md_table(table_frame(cells, "<br>")), "",
        "## What each cell beats", "",
        "Counts pooled over seeds against the blind reference (one seed's trials: it replays "
        "the same plan at every seed) and against Active+Layered: one-sided Fisher exact tests "
        f"(`scipy.stats.fisher_exact`); `above`/`below` at p < {ALPHA}, `≈` indistinguishable "
        "(the smaller of the two one-sided p-values shown). `comparisons.csv` has every "
        "p-value and the difference of the rates with its 95% Newcombe interval.", "",
        _md_table(verdict_frame(comparisons)), "",
        "## Paper (Hiruma et al., RA-L 2022, Table I) vs ours (mean over seeds)", "",
        _md_table(paper_frame(cells)), "",
        "## Failure reasons (trials, summed over seeds)", "",
        _md_table(failure_frame(used)), "",
        "## Learning and success curves", "",
        "Validation joint loss per epoch and, where the runs logged it, the closed-loop "
        "success rate at the first selection layouts during training "
        "(`eval.curve_every_n_epochs`).", "",
        "![learning curves](learning_curves.png)" if has_fig
        else no_curve_note(used), "",
        "## Provenance", "", *provenance_lines(used, excluded), "",
    ]
    files.md.write_text("\n".join(md))
    return dataclasses.replace(files, figure=figure if has_fig else None)


# --- the lever table ----------------------------------------------------------------------------


def with_baseline_runs(runs: pd.DataFrame, run_ids: Sequence[str], baseline: str,
                       layout_set: str = "selection") -> pd.DataFrame:
    """``runs`` with the ``baseline`` lever of each named run's model made of exactly the named
    runs (full ids or unique prefixes; each FINISHED on ``layout_set``, one per model and seed),
    whatever lever they are tagged with: a baseline composed of plain fits of the recipe, such
    as one at the lever's thread count. Other models' ``baseline`` runs are kept."""
    chosen = []
    for rid in run_ids:
        hits = runs[runs["run_id"].astype(str).str.startswith(rid)]
        if len(hits) != 1:
            raise ReportError(f"--baseline-runs {rid}: {'no' if hits.empty else len(hits)} "
                              "run(s) of the experiment start with it; give a longer id")
        row = hits.iloc[0]
        if row["status"] != "FINISHED" or row.get("layout_set", "test") != layout_set:
            raise ReportError(f"--baseline-runs {rid}: run {row['run_id']} is {row['status']} "
                              f"on the {row.get('layout_set', 'test')} layouts; a baseline run "
                              f"must be FINISHED on the {layout_set} layouts")
        chosen.append(row)
    picked = pd.DataFrame(chosen)
    twice = picked[picked.duplicated(["model", "seed"], keep=False)]
    if not twice.empty:
        raise ReportError(f"--baseline-runs: runs {' '.join(twice['run_id'])} are the same "
                          "model and seed; give one run per seed")
    keep = runs[~((runs["lever"].astype(str) == baseline) & runs["model"].isin(picked["model"]))]
    return pd.concat([keep, picked.assign(lever=baseline)], ignore_index=True)


class LeverCell(NamedTuple):
    """One (lever, model, motion) of the lever table before its comparisons: the pooled count
    of ``trials``, one entry per seed in ``per_seed``/``seeds``/``run_ids``, and where it came
    from (``store``, or a record's ``path@commit``)."""
    count: int
    trials: int
    per_seed: list[str]
    seeds: list[str]
    run_ids: list[str]
    commits: list[str]
    failures: str
    source: str


def lever_frame(runs: pd.DataFrame, layout_set: str = "selection",
                baseline: str = "baseline", records: pd.DataFrame | None = None
                ) -> pd.DataFrame:
    """One row per (lever, model, motion) from the runs tagged ``dava.lever`` and evaluated on
    ``layout_set`` (FINISHED, with success metrics; the newest per lever, model and seed):
    per-seed counts, the pooled count, and against the ``baseline`` lever of the same model
    the difference of the pooled rates, its Newcombe interval and one-sided Fisher p-values
    (``above``/``below`` at p < 0.05, else ``≈``), and against Active+Layered under the same
    lever the same test (``vs_al``, ``p_above_al``: p of "this model's rate is higher",
    ``p_below_al``; the other models' rows). :func:`with_baseline_runs` composes the
    baseline from named runs first. ``records`` (:func:`read_records`) adds the rows of
    (lever, model) pairs this store has no run of, from earlier lever tables: column
    ``source`` says which rows are the store's (``store``) and which a record's (its path)."""
    ok = runs[(runs["status"] == "FINISHED") & (runs["lever"].astype(str) != "")
              & (runs.get("layout_set", "test") == layout_set)]
    ok = ok[[_has_success(r) for _, r in ok.iterrows()]] if len(ok) else ok
    ok = ok.sort_values("start_time", ascending=False).drop_duplicates(
        ["lever", "model", "seed"])
    pooled: dict[tuple[str, str, str], LeverCell] = {}
    for (lever, model), sub in ok.groupby(["lever", "model"]):
        sub = sub.sort_values("seed")
        for motion, _ in ROWS:
            kc, nc = tr.success_metric(motion, "count"), tr.success_metric(motion, "trials")
            if kc not in sub:
                continue
            has = sub[sub[kc].notna()]
            if has.empty:
                continue
            ks = [int(round(v)) for v in has[kc]]
            ns = [int(round(v)) for v in has[nc]]
            if model in REFERENCES and len(set(zip(ks, ns, strict=True))) == 1:
                # as in Table I (build_cells): a reference replays the same trials at every
                # seed, so its seeds are one measurement, not three
                has, ks, ns = has.iloc[:1], ks[:1], ns[:1]
            pooled[(str(lever), str(model), motion)] = LeverCell(
                sum(ks), sum(ns), [f"{k}/{n}" for k, n in zip(ks, ns, strict=True)],
                [_seed_label(r) for _, r in has.iterrows()], list(has["run_id"]),
                sorted({str(c) for c in has["commit"] if str(c)}), _failures(has, motion),
                "store")
    live = {(lever, model) for lever, model, _ in pooled}
    for r in (records.itertuples() if records is not None else ()):
        if (r.lever, r.model) in live:  # the store's own runs of a lever win over a record
            continue
        pooled[(r.lever, r.model, r.motion)] = LeverCell(
            int(r.count), int(r.trials), str(r.per_seed).split(), str(r.seeds).split(),
            str(r.run_ids).split(), str(r.commits).split(), str(r.failures), r.source)
    # the blind reference every row is also compared with: the baseline lever's, else the
    # store's only one, else the table's only one (several, none of them the baseline's: none)
    def blind_of(motion: str) -> list[LeverCell]:
        refs = {lv: v for (lv, m, mo), v in pooled.items() if m == "mean_plan" and mo == motion}
        store = [v for v in refs.values() if v.source == "store"]
        return [refs[baseline]] if baseline in refs else (store if store else list(refs.values()))
    blinds = {motion: blind_of(motion) for motion, _ in ROWS}
    rows = []
    for (lever, model, motion), cell in sorted(pooled.items()):
        k, n = cell.count, cell.trials
        row: dict[str, object] = dict(lever=lever, model=model, motion=motion,
                                      seeds=" ".join(cell.seeds), per_seed=" ".join(cell.per_seed),
                                      count=k, trials=n, rate=k / n, failures=cell.failures,
                                      run_ids=" ".join(cell.run_ids),
                                      commits=" ".join(cell.commits), source=cell.source)
        base = pooled.get((baseline, model, motion))
        if base is not None and lever != baseline:
            kb, nb = base.count, base.trials
            lo, hi = newcombe_interval(k, n, kb, nb)
            pa, pb, verdict = one_sided_tests(k, n, kb, nb, baseline)
            # not versus(): diff_low/diff_high are the names --record reads from older tables
            row.update(diff_vs_baseline=k / n - kb / nb, diff_low=lo, diff_high=hi,
                       p_above_baseline=pa, p_below_baseline=pb, vs_baseline=verdict)
        if model not in REFERENCES and len(blinds.get(motion, [])) == 1:
            kb, nb = blinds[motion][0].count, blinds[motion][0].trials
            pa, pb, verdict = one_sided_tests(k, n, kb, nb, "blind")
            row.update(p_above_blind=pa, p_below_blind=pb, vs_blind=verdict)
        # under one lever, the models against each other: what Table I's A+L column asks,
        # on the selection layouts (a lever applied alike to several models)
        al = pooled.get((lever, PROPOSED, motion))
        if al is not None and model != PROPOSED and model not in REFERENCES:
            row.update(versus(k, n, al.count, al.trials, "al", "A+L"))
        rows.append(row)
    return pd.DataFrame(rows)


RECORD_COLUMNS = ("lever", "model", "motion", "seeds", "per_seed", "count", "trials",
                  "failures", "run_ids", "commits")


def record_source(path: Path) -> str:
    """``path``, with ``@<commit>`` (the last commit that wrote it) when git tracks it unchanged:
    a table that replaces its own record still names the version its rows came from."""
    try:
        cwd = path.resolve().parent
        dirty = subprocess.run(["git", "status", "--porcelain", "--", path.name], cwd=cwd,
                               capture_output=True, text=True, timeout=10)
        last = subprocess.run(["git", "log", "-1", "--format=%h", "--", path.name], cwd=cwd,
                              capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return str(path)
    commit = last.stdout.strip()
    if dirty.returncode or last.returncode or dirty.stdout.strip() or not commit:
        return str(path)
    return f"{path}@{commit}"


def read_records(paths: Sequence[str | Path], levers: Sequence[str]) -> pd.DataFrame:
    """The rows of ``levers`` from earlier lever tables (``levers.csv`` files that
    ``dava-report --levers`` wrote), with their path as ``source`` (:func:`record_source`): a
    store that is gone (another machine, a lost ``mlruns/``) still gives the counts a lever is
    compared with.
    A record's rows that were themselves taken from a record keep their first source.
    ``ReportError`` for a missing or foreign file or a lever none of them holds."""
    frames = []
    for path in paths:
        path = Path(path)
        try:
            frame = pd.read_csv(path, dtype={"seeds": str, "per_seed": str, "run_ids": str,
                                             "commits": str, "failures": str})
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
            raise ReportError(f"--record {path}: cannot read it ({exc}); give the levers.csv "
                              "of a lever table (reports/<experiment>-levers*/levers.csv)"
                              ) from exc
        missing = [c for c in RECORD_COLUMNS if c not in frame]
        if missing:
            raise ReportError(f"--record {path}: not a lever table's levers.csv (no column(s) "
                              f"{', '.join(missing)})")
        frame = frame[frame["lever"].astype(str).isin(levers)].copy()
        frame["failures"] = frame["failures"].fillna("")
        first = frame["source"] if "source" in frame else pd.Series("store", index=frame.index)
        here = record_source(path)
        frame["source"] = [here if str(v) in ("store", "nan") else str(v) for v in first]
        frames.append(frame[[*RECORD_COLUMNS, "source"]])
    found = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(
        columns=[*RECORD_COLUMNS, "source"])
    absent = sorted(set(levers) - set(found["lever"].astype(str)))
    if absent:
        raise ReportError(f"--record: no row of lever(s) {', '.join(absent)} in "
                          f"{', '.join(map(str, paths))}; --record-levers names the levers "
                          "to take (default: the --baseline lever)")
    # the first record that holds a (lever, model) pair gives it
    return found.drop_duplicates(["lever", "model", "motion"], keep="first")


def _seed_label(run: pd.Series) -> str:
    """A run's seed in the lever table; an ensemble's members in braces: ``{0,1,2}``."""
    members = str(run.get("ensemble_seeds", "") or "")
    return f"{{{members}}}" if members else str(int(run["seed"]))


def _failures(runs: pd.DataFrame, motion: str) -> str:
    """The failure reasons of ``motion`` pooled over ``runs`` (the ``failure/<motion>/<reason>``
    counts the evaluation logs), most frequent first: ``"tool_never_grasped 29, ..."``."""
    prefix = f"failure/{motion}/"
    counts = {c[len(prefix):]: int(runs[c].fillna(0).sum()) for c in runs.columns
              if str(c).startswith(prefix)}
    ranked = sorted(((v, k) for k, v in counts.items() if v > 0), key=lambda x: (-x[0], x[1]))
    return ", ".join(f"{k} {v}" for v, k in ranked)


def loss_jump(history: Sequence[tuple[int, int, float]]) -> float:
    """The largest ratio of an epoch's training loss to the lowest of the epochs before it
    (1.0: never above its best so far; 10 or more: an update that went too far, a spike), from
    ``(timestamp, step, value)`` entries; where a step was logged more than once (a resumed or
    restarted fit), its last entry counts. NaN with fewer than two epochs."""
    last: dict[int, float] = {}
    for _, step, value in sorted(history):
        last[int(step)] = float(value)
    values = [last[k] for k in sorted(last)]
    if len(values) < 2:
        return float("nan")
    best, jump = values[0], 1.0
    for v in values[1:]:
        if best > 0:
            jump = max(jump, v / best)
        best = min(best, v)
    return jump


def epochs_to_loss(history: Sequence[tuple[int, int, float]], target: float) -> int | None:
    """The first epoch count (step + 1) at which a logged validation loss is at or below
    ``target``, from ``(timestamp, step, value)`` entries (a step logged twice: its last
    entry); None when it never is. "The same learning in less time" is read from it."""
    last: dict[int, float] = {}
    for _, step, value in sorted(history):
        last[int(step)] = float(value)
    return next((k + 1 for k in sorted(last) if last[k] <= target), None)


TRIALS_ARTIFACT = "eval/trials.csv"


def run_trials(client: MlflowClient, run_id: str, cache: dict[str, pd.DataFrame | None]
               ) -> pd.DataFrame | None:
    """The ``eval/trials.csv`` a run logged (None when it has none), read once per run."""
    import tempfile

    from mlflow.exceptions import MlflowException

    if run_id not in cache:
        with tempfile.TemporaryDirectory(prefix="dava-trials-") as tmp:
            try:
                local = tr.download_artifact(client, run_id, TRIALS_ARTIFACT, tmp)
                cache[run_id] = pd.read_csv(local)
            except (MlflowException, OSError):  # no such artifact (an older tracked eval)
                cache[run_id] = None
    return cache[run_id]


def blind_overlap_table(client: MlflowClient, frame: pd.DataFrame, baseline: str = "baseline"
                        ) -> tuple[pd.DataFrame, str]:
    """Per (lever, model, motion) of the lever table: successes on the layouts the blind
    reference solves and on those it fails (:mod:`dava_core.analysis.blind_overlap`), and a
    note on what was left out. The reference is the one the verdict column uses: the
    ``baseline`` lever's blind, else the store's only one."""
    from dava_core.analysis.blind_overlap import overlap_frame

    cache: dict[str, pd.DataFrame | None] = {}
    if "source" in frame:  # a record's runs are not in this store: no trials to read
        frame = frame[frame["source"] == "store"]
    blinds = frame[frame["model"] == "mean_plan"]
    ref = blinds[blinds["lever"] == baseline]
    if ref.empty and blinds["lever"].nunique() == 1:
        ref = blinds
    if ref.empty:
        return pd.DataFrame(), (f"no blind reference (`mean_plan`) in the `{baseline}` lever, "
                                "and not exactly one in the store")
    reference = run_trials(client, str(ref["run_ids"].iloc[0]).split()[0], cache)
    if reference is None:
        return pd.DataFrame(), "the blind reference's run has no trials.csv"
    groups: dict[tuple[str, str], list[pd.DataFrame]] = {}
    missing: list[str] = []
    for (lever, model), sub in frame.groupby(["lever", "model"]):
        if model in REFERENCES:
            continue
        trials = [(i, run_trials(client, i, cache)) for i in lever_run_ids(sub)]
        missing += [f"{lever} {i[:8]}" for i, t in trials if t is None]
        groups[(str(lever), str(model))] = [t for _, t in trials if t is not None]
    groups = {k: v for k, v in groups.items() if v}
    motions = [m for m, _ in ROWS]
    note = f"runs without trials.csv left out: {', '.join(missing)}" if missing else ""
    return overlap_frame(reference, groups, motions), note


def _overlap_md(overlap: pd.DataFrame, note: str, labels: dict[str, str]) -> list[str]:
    """The lever table's section on where the successes fall, against the blind."""
    head = ["## Where they succeed, against the blind", "",
            "Successes pooled over seeds on the layouts the blind reference solves and on "
            "those it fails (the same seeded layouts in every run; "
            "`dava_core.analysis.blind_overlap`). A model that only replays a plan succeeds "
            "where the blind does; success where the blind fails is what seeing adds. p: "
            "one-sided Fisher, success more often where the blind fails than where it "
            "succeeds.", ""]
    if overlap.empty:
        return [*head, f"Not computed: {note}.", ""]
    table = pd.DataFrame({
        "lever": overlap["lever"], "model": overlap["model"].map(lambda m: labels.get(m, m)),
        "motion": overlap["motion"],
        "where the blind succeeds": [f"{k}/{n}" for k, n in zip(overlap["on_solved"],
                                                              overlap["solved"], strict=True)],
        "where the blind fails": [f"{k}/{n}" for k, n in zip(overlap["on_failed"],
                                                           overlap["failed"], strict=True)],
        "p (more where it fails)": [_p_text(p) for p in overlap["p_more_on_failed"]],
    }).set_index("lever")
    return [*head, _md_table(table), "", *([f"{note}.", ""] if note else [])]


def _p_text(p: float) -> str:
    return EMPTY if pd.isna(p) else (f"{p:.2g}" if p < 0.01 else f"{p:.2f}")


def lever_run_ids(frame: pd.DataFrame) -> list[str]:
    """The run ids a lever table (:func:`lever_frame`) counts, sorted."""
    return sorted({i for cell in frame["run_ids"] for i in str(cell).split()})


def lever_training_frame(runs: pd.DataFrame, frame: pd.DataFrame,
                         jumps: dict[str, float] | None = None,
                         to_target: dict[str, int | None] | None = None) -> pd.DataFrame:
    """Per (lever, model) of the lever table: each seed's last validation joint loss, fit
    minutes, torch threads and, given ``jumps`` (run id -> :func:`loss_jump`), the largest
    training-loss jump, and given ``to_target`` (run id -> :func:`epochs_to_loss` of the
    baseline's median last validation loss), the epochs it took to reach it (``-`` for a run
    that did not train: a reference, or a re-evaluation; ``never`` for one that did not reach
    it; threads ``-`` where the run does not record them)."""
    used = runs[runs["run_id"].isin(lever_run_ids(frame))].sort_values("seed")
    rows = []
    for (lever, model), sub in used.groupby(["lever", "model"], sort=True):
        # an experiment of re-evaluations only has no such column at all: one '-' per seed
        none = pd.Series(float("nan"), index=sub.index)
        loss = sub[tr.VAL_LOSS_JOINT] if tr.VAL_LOSS_JOINT in sub else none
        fit = sub["time/fit_s"] if "time/fit_s" in sub else none
        rows.append(dict(lever=lever, model=model, seeds=" ".join(
            _seed_label(r) for _, r in sub.iterrows() if pd.notna(r["seed"])),
            val_loss_joint=" ".join("-" if pd.isna(v) else f"{v:.2e}" for v in loss),
            fit_min=" ".join("-" if pd.isna(v) else f"{v / 60:.0f}" for v in fit),
            threads=" ".join(str(v) or "-" for v in sub["torch_threads"]),
            loss_jump=" ".join(
                "-" if pd.isna(j := (jumps or {}).get(str(r), float("nan"))) else f"x{j:.1f}"
                for r in sub["run_id"]),
            epochs_to_baseline=" ".join(
                "-" if str(r) not in (to_target or {}) else
                ("never" if (e := (to_target or {})[str(r)]) is None else str(e))
                for r in sub["run_id"])))
    return pd.DataFrame(rows)


TRAINING_COLUMNS = (tr.VAL_LOSS_JOINT, "time/fit_s", "torch_threads")


def with_source_training(client: MlflowClient, runs: pd.DataFrame, run_ids: Sequence[str]
                         ) -> tuple[pd.DataFrame, dict[str, str]]:
    """``runs`` with the training figures (:data:`TRAINING_COLUMNS`) of every re-evaluation
    among ``run_ids`` (a run with ``dava.source_run`` and no validation loss of its own) taken
    from the runs whose checkpoints it evaluated, and ``{re-evaluation: source run}`` for the
    histories (single sources only). Why: a lever baseline re-evaluated on the selection
    layouts from a table's fits is those fits; its row would otherwise say nothing of how they
    trained. An ensemble's row gets its members' mean last validation loss and the sum of their
    fit times (what the ensemble cost to train). A source run that is gone leaves the row as it
    was (``-``)."""
    from mlflow.exceptions import MlflowException

    out = runs.copy()
    trained_by: dict[str, str] = {}
    for col in TRAINING_COLUMNS:
        if col not in out:
            out[col] = float("nan") if col != "torch_threads" else ""
    for i, row in out[out["run_id"].isin(set(run_ids))].iterrows():
        sources = str(row.get("source_run", "") or "").split()
        if not sources or pd.notna(row[tr.VAL_LOSS_JOINT]):
            continue  # not a re-evaluation, or a run that trained itself
        try:
            srcs = [client.get_run(s) for s in sources]
        except MlflowException:
            continue
        if len(srcs) == 1:
            trained_by[str(row["run_id"])] = sources[0]
        losses = [r.data.metrics[tr.VAL_LOSS_JOINT] for r in srcs
                  if tr.VAL_LOSS_JOINT in r.data.metrics]
        fits = [r.data.metrics["time/fit_s"] for r in srcs if "time/fit_s" in r.data.metrics]
        if len(losses) == len(srcs):
            out.at[i, tr.VAL_LOSS_JOINT] = sum(losses) / len(losses)
        if len(fits) == len(srcs):
            out.at[i, "time/fit_s"] = sum(fits)
        threads = {r.data.params.get("torch_threads", "") for r in srcs}
        out.at[i, "torch_threads"] = threads.pop() if len(threads) == 1 else ""
    return out, trained_by


def baseline_loss_targets(runs: pd.DataFrame, frame: pd.DataFrame, baseline: str
                          ) -> dict[str, float]:
    """Per model: the median last validation joint loss of the ``baseline`` lever's runs (the
    loss another lever must reach to learn as much; models without one are left out)."""
    if tr.VAL_LOSS_JOINT not in runs:
        return {}
    used = runs[runs["run_id"].isin(lever_run_ids(frame)) & (runs["lever"] == baseline)]
    return {str(m): float(v) for m, v in
            used.groupby("model")[tr.VAL_LOSS_JOINT].median().dropna().items()}


def _targets_text(targets: dict[str, float], labels: dict[str, str]) -> str:
    return ", ".join(f"{labels.get(m, m)} {v:.2e}" for m, v in sorted(targets.items())) or \
        "no baseline run logged one"


def write_lever_table(client: MlflowClient, experiment: str, out: Path,
                      layout_set: str = "selection", baseline: str = "baseline",
                      baseline_runs: Sequence[str] = (), records: Sequence[str | Path] = (),
                      record_levers: Sequence[str] = ()) -> Path:
    """``<out>/<experiment>-levers/levers.{md,csv}`` from the experiment's lever runs; against
    another baseline than ``baseline`` (or one composed of ``baseline_runs``):
    ``<out>/<experiment>-levers-vs-<baseline>/``, beside the main table. ``records``: earlier
    levers.csv files whose rows of ``record_levers`` (default: the baseline) join the table
    where this store has no run of them (:func:`read_records`)."""
    recorded = read_records(records, list(record_levers) or [baseline]) if records else None
    runs = load_runs(client, experiment)
    if baseline_runs:
        runs = with_baseline_runs(runs, baseline_runs, baseline, layout_set)
    frame = lever_frame(runs, layout_set, baseline, recorded)
    if frame.empty:
        raise ReportError(f"experiment {experiment!r} has no FINISHED run tagged with a lever "
                          f"(tracking.lever=...) on the {layout_set} layouts")
    suffix = "" if baseline == "baseline" and not baseline_runs else f"-vs-{tr._slug(baseline)}"
    folder = Path(out) / f"{tr._slug(experiment)}-levers{suffix}"
    folder.mkdir(parents=True, exist_ok=True)
    frame.to_csv(folder / "levers.csv", index=False)
    labels = dict(columns())
    from_record = frame["source"] != "store"
    table = pd.DataFrame({
        "lever": [f"{lv} (record)" if rec else lv
                  for lv, rec in zip(frame["lever"], from_record, strict=True)],
        "model": frame["model"].map(lambda m: labels.get(m, m)),
        "motion": frame["motion"], "seeds": frame["seeds"], "per seed": frame["per_seed"],
        "pooled": [f"{k}/{n}" for k, n in zip(frame["count"], frame["trials"], strict=True)],
        f"vs {baseline}": [
            (f"{r.vs_baseline} ({r.diff_vs_baseline:+.0%}, [{r.diff_low:+.0%}, "
             f"{r.diff_high:+.0%}])") if isinstance(getattr(r, "vs_baseline", None), str)
            else EMPTY for r in frame.itertuples()],
        "vs the blind": [
            (f"{r.vs_blind} (p {_p_text(min(r.p_above_blind, r.p_below_blind))})")
            if isinstance(getattr(r, "vs_blind", None), str) else EMPTY
            for r in frame.itertuples()],
        "vs Active+Layered, same lever": [
            (f"{r.vs_al} ({r.diff_vs_al:+.0%}, p {_p_text(min(r.p_above_al, r.p_below_al))})")
            if isinstance(getattr(r, "vs_al", None), str) else EMPTY
            for r in frame.itertuples()],
        "failures (pooled)": frame["failures"].replace("", EMPTY),
    }).set_index("lever")
    runs, trained_by = with_source_training(client, runs, lever_run_ids(frame))
    jumps = {rid: loss_jump([(m.timestamp, m.step, m.value)
                             for m in _history(client, trained_by.get(rid, rid), tr.TRAIN_LOSS)])
             for rid in lever_run_ids(frame)}
    targets = baseline_loss_targets(runs, frame, baseline)
    model_of = dict(zip(runs["run_id"], runs["model"], strict=True))
    to_target = {}
    for rid in lever_run_ids(frame):
        history = [(m.timestamp, m.step, m.value)
                   for m in _history(client, trained_by.get(rid, rid), tr.VAL_LOSS_JOINT)]
        if history and model_of.get(rid) in targets:
            to_target[rid] = epochs_to_loss(history, targets[model_of[rid]])
    training = lever_training_frame(runs, frame, jumps, to_target)
    training["model"] = training["model"].map(lambda m: labels.get(m, m))
    training = training.rename(columns={
        "val_loss_joint": "last val joint loss, per seed", "fit_min": "fit minutes, per seed",
        "threads": "torch threads, per seed",
        "loss_jump": "largest train-loss jump, per seed",
        "epochs_to_baseline": f"epochs to the {baseline} val loss, per seed"})
    stamp = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    commits = sorted({c for cs in frame["commits"] for c in str(cs).split()})  # runs used
    overlap, overlap_note = blind_overlap_table(client, frame, baseline)
    if not overlap.empty:
        overlap.to_csv(folder / "blind_overlap.csv", index=False)
    else:  # a table of an earlier store must not stand beside this one's
        (folder / "blind_overlap.csv").unlink(missing_ok=True)

    md = [f"# Levers — experiment `{experiment}`, {layout_set} layouts", "",
          f"Generated {stamp} by `dava-report --levers` from the runs tagged `dava.lever` "
          f"(`tracking.lever=NAME`). Counts per seed and pooled; against the `{baseline}` "
          "lever of the same model: the difference of the pooled rates with its 95% Newcombe "
          f"interval, `above`/`below` at one-sided Fisher p < {ALPHA}, `≈` otherwise; against "
          "the blind reference (`mean_plan`: the baseline lever's, else this store's only one, "
          "else the table's only one) the same test, with the smaller one-sided p; against "
          "Active+Layered under the same lever (the other models' rows) the same test and the "
          "difference of the rates. A lever is taken only when it holds over three seeds.", "",
          _md_table(table), "",
          *([f"`(record)`: not this store's runs; the counts, run ids and commits of an "
             f"earlier lever table ({', '.join(sorted(set(frame.loc[from_record, 'source'])))}"
             "), given with `--record`. Their training is in that table.", ""]
            if from_record.any() else []),
          "Training, per seed (`-`: a reference, which did not train; a re-evaluation of one "
          "run's checkpoint shows that run's training; an ensemble's row its members' mean "
          "validation loss and the sum of their fit minutes). A "
          "fit at another thread count is another fit (docs/models.md): compare levers at the "
          "same one. The largest train-loss jump is the most an epoch's training loss rose "
          "above the lowest before it (x1.0: never; x10 or more: a spike, an update that went "
          "too far). Epochs to the baseline's validation loss: the first validation epoch "
          f"at which the run's joint loss was at or below the median last one of the "
          f"`{baseline}` runs of its model ({_targets_text(targets, labels)}; `never`: not "
          "reached; validation runs every `trainer.val_every_n_epochs`): less is the same "
          "fit in fewer updates.", "",
          _md_table(training.set_index("lever")), "",
          *_overlap_md(overlap, overlap_note, labels),
          f"- Commit(s): {', '.join(commits) or '(none recorded)'}",
          "- Runs (per seed, in the seeds' order):",
          *[f"  - {r.lever}, {labels.get(r.model, r.model)}: {r.run_ids}"
            for r in frame.drop_duplicates(["lever", "model"]).itertuples()], ""]
    (folder / "levers.md").write_text("\n".join(md))
    return folder / "levers.md"


def main(argv: Sequence[str] | None = None) -> int:
    """``dava-report --experiment NAME [--out reports/] [--tracking-uri URI]``."""
    parser = argparse.ArgumentParser(prog="dava-report", description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", required=True, help="MLflow experiment name")
    parser.add_argument("--out", type=Path, default=None,
                        help="report root (default: <repo>/reports)")
    parser.add_argument("--tracking-uri", default=None,
                        help="default: $MLFLOW_TRACKING_URI, else sqlite under the repo")
    parser.add_argument("--layout-set", choices=("test", "selection"), default=None,
                        help="report the runs evaluated on these layouts (default: test for "
                             "Table I, selection for --levers; a selection Table I goes to "
                             "reports/<experiment>-selection/)")
    parser.add_argument("--levers", action="store_true",
                        help="write the lever table (reports/<experiment>-levers/levers.md) "
                             "from the runs tagged tracking.lever=NAME instead of Table I; "
                             "default layout set: selection")
    parser.add_argument("--baseline", default="baseline",
                        help="the lever the others are compared with (--levers; default "
                             "baseline); another one writes reports/<experiment>-levers-vs-"
                             "<name>/")
    parser.add_argument("--baseline-runs", nargs="+", default=(), metavar="RUN_ID",
                        help="--levers: the baseline is these runs (one per seed; ids or "
                             "unique prefixes), whatever lever they are tagged with, named "
                             "--baseline in the table: e.g. plain fits of the recipe at the "
                             "levers' thread count")
    parser.add_argument("--record", action="append", default=[], metavar="LEVERS_CSV",
                        help="--levers: an earlier lever table's levers.csv; its rows of the "
                             "--record-levers (default: the --baseline lever) join the table "
                             "where this store has no run of them, marked (record). "
                             "Repeatable")
    parser.add_argument("--record-levers", nargs="+", default=(), metavar="LEVER",
                        help="--levers --record: the levers to take from the record(s)")
    args = parser.parse_args(argv)
    if (args.record or args.record_levers) and not args.levers:
        print("dava-report: error: --record adds rows to a lever table: give --levers too",
              file=sys.stderr)
        return 2
    if args.record_levers and not args.record:
        print("dava-report: error: --record-levers names levers of a --record file: give "
              "--record LEVERS_CSV too", file=sys.stderr)
        return 2
    if args.baseline_runs and not args.levers:
        print("dava-report: error: --baseline-runs composes the baseline of a lever table: "
              "give --levers too", file=sys.stderr)
        return 2
    if args.levers:
        try:
            client = tr.connect(args.tracking_uri)
            path = write_lever_table(client, args.experiment,
                                     args.out or tr.repo_root() / "reports",
                                     args.layout_set or "selection", args.baseline,
                                     args.baseline_runs, args.record, args.record_levers)
        except (ReportError, tr.TrackingError) as exc:
            print(f"dava-report: error: {exc}", file=sys.stderr)
            return 2
        extra = ", blind_overlap.csv" if (path.parent / "blind_overlap.csv").is_file() else ""
        print(f"dava-report: wrote {path}, levers.csv{extra}")
        return 0
    try:
        client = tr.connect(args.tracking_uri)
        files = write_report(client, args.experiment, args.out or tr.repo_root() / "reports",
                             layout_set=args.layout_set or "test")
    except (ReportError, tr.TrackingError) as exc:
        print(f"dava-report: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-report: wrote {files.md.parent}/success_rates.{{md,csv,tex}}, "
          f"{files.comparisons_csv.name}"
          + (f" and {files.figure.name}" if files.figure else ""))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
