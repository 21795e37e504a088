"""A study's report: ``trials.{md,csv}``, the optimisation history and importances."""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from dava_core.experiments.tracking import store_label

from .spec import ATTR_EPOCHS, ATTR_RUN, ATTR_WORKER, TuneSpec, _override_value
from .storage import safe_url
from .study import best_trial


def write_report(study: optuna.Study, out_dir: Path, spec: TuneSpec | None = None,
                 storage_url: str | None = None) -> dict[str, Path]:
    """``trials.md``, ``trials.csv``, ``optimization_history.png`` and (two or more COMPLETE
    trials that differ in a parameter) ``param_importances.png`` under ``out_dir``."""
    import pandas as pd

    out_dir.mkdir(parents=True, exist_ok=True)
    trials = sorted(study.get_trials(deepcopy=False), key=lambda t: t.number)
    names = [p.key for p in spec.params] if spec else sorted({k for t in trials
                                                              for k in t.params})
    rows = []
    for t in trials:
        dur = (t.datetime_complete - t.datetime_start).total_seconds() \
            if t.datetime_complete and t.datetime_start else None
        rows.append({"number": t.number, "state": t.state.name, "value": t.value,
                     **{n: t.params.get(n) for n in names},
                     "epochs": t.user_attrs.get(ATTR_EPOCHS),
                     "worker": t.user_attrs.get(ATTR_WORKER),
                     "duration_s": round(dur, 2) if dur is not None else None,
                     "mlflow_run_id": t.user_attrs.get(ATTR_RUN)})
    df = pd.DataFrame(rows, columns=["number", "state", "value", *names, "epochs", "worker",
                                     "duration_s", "mlflow_run_id"])
    files = {"csv": out_dir / "trials.csv", "md": out_dir / "trials.md"}
    _atomic_write(files["csv"], df.to_csv(index=False))
    notes: list[str] = []
    files.update(_plots(study, out_dir, notes))
    best = best_trial(study)
    counts = {s.name: sum(1 for t in trials if t.state == s) for s in TrialState}
    lines = [f"# Study `{study.study_name}`", ""]
    if spec:
        lines += [f"- tune file: `{spec.path.name}`; objective `{spec.objective}` "
                  f"({spec.direction}), pruning on `{spec.pruning_metric}`",
                  f"- budget: {spec.n_trials} finished (COMPLETE + PRUNED) trials"]
    if storage_url:
        lines.append(f"- storage: {store_label(safe_url(storage_url))}")
    lines.append("- trials: " + ", ".join(f"{v} {k}" for k, v in counts.items() if v))
    if best is not None:
        lines.append(f"- best: trial {best.number}, value {best.value:.6g}, "
                     + ", ".join(f"`{k}={_override_value(v)}`" for k, v in best.params.items()))
    lines += [f"- {n}" for n in notes]
    lines += ["", _markdown_table(df)]
    _atomic_write(files["md"], "\n".join(lines) + "\n")
    return files


def _markdown_table(df: Any) -> str:
    def cell(v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return ""
        if isinstance(v, float):
            return f"{v:.6g}"
        return str(v).replace("|", "\\|")

    head = "| " + " | ".join(map(str, df.columns)) + " |"
    sep = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(cell(v) for v in row) + " |"
            for row in df.astype(object).itertuples(index=False)]
    return "\n".join([head, sep, *body])


def _plots(study: optuna.Study, out_dir: Path, notes: list[str]) -> dict[str, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as vm

    out: dict[str, Path] = {}
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if complete:
            ax = vm.plot_optimization_history(study)
            out["history"] = _save(ax.figure, out_dir / "optimization_history.png")
            plt.close("all")
        else:
            notes.append("optimization_history.png: no COMPLETE trial yet")
        varying = [k for k in {k for t in complete for k in t.params}
                   if len({json.dumps(t.params.get(k)) for t in complete}) > 1]
        if len(complete) < 2 or not varying:
            notes.append("param_importances.png: needs two COMPLETE trials that differ in a "
                         f"parameter (have {len(complete)} COMPLETE)")
        else:
            try:
                ax = vm.plot_param_importances(
                    study, evaluator=optuna.importance.FanovaImportanceEvaluator(seed=0))
                out["importances"] = _save(ax.figure, out_dir / "param_importances.png")
                plt.close("all")
            except Exception as exc:  # e.g. too few distinct values for the evaluator
                notes.append(f"param_importances.png: not computed ({type(exc).__name__}: "
                             f"{exc})")
    return out


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.png")
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)
    return path


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
