"""``dava-generalise``: the paper's generalisation tests on the trained models of an experiment.

::

    dava-generalise --experiment table1-quick32   # after `make table`; three seeds: ~30 min
    dava-generalise --experiment table1-quick32 --trials 20 --conditions tool:rake relocation

For every run the Table I report uses (newest FINISHED run per model and seed,
:func:`dava_core.experiments.report.select_runs`; the expert and the blind reference
included), each condition
is evaluated closed loop on ``--trials`` seeded layouts (the same layouts for every model):

=================  ===========================================================================
``tool:<name>``    dragging with an untrained tool (``l_hook``, ``rake``, ``long_t``) in place
                   of the trained squeegee (paper Section V-C: every new tool succeeds)
``distractors``    dragging with the trained tool while two untrained tools lie on the far
                   side of the table
``relocation``     dragging, and right after the drag (control step 62) the bottle is put back
                   at a distant place: success = it is in the close range at the end, i.e. the
                   model dragged again (paper: it drags again instead of picking); horizon of
                   the consecutive motion. The expert column re-plans here
                   (``ExpertPolicy(replan=True)``: once its drag is done and the bottle rests
                   outside the close range, it takes the tool again and drags again), so the
                   row has a reference that can succeed; the blind column, which replays one
                   drag, shows what a policy that does not react scores.
=================  ===========================================================================

Each (run, condition) result is an MLflow run in experiment ``<experiment>-generalisation``,
linked to its source by the tag ``dava.source_run`` (and named ``<model>-s<seed>/<condition>``),
with ``success/dragging/{count,trials,rate}`` and the failure reasons; re-running the command
reuses FINISHED results of the same source run, condition, trials and seed. The table
``reports/<experiment>/generalisation.{md,csv}`` gives k/n with 95% Wilson intervals per
condition and model.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from dava_sim.layouts import TRAINED_TOOL, Layout, add_relocation, sample_test_layouts
from dava_sim.scene import TOOL_NAMES

from dava_core.experiments import cells
from dava_core.experiments import tracking as tr
from dava_core.experiments.report import (
    ReportError,
    _md_table,
    load_runs,
    select_runs,
    wilson_interval,
)

MOTION = "dragging"  # every condition is a drag; only the layouts and the horizon differ
RELOCATE_STEP = 62  # the drag ends at frame 60; the bottle is moved back just after
DISTRACTORS = ("l_hook", "long_t")
DEFAULT_SEED = 3000  # layout seeds of these tests: far from evaluation (1000) and val seeds
TAG_SOURCE = tr.TAG_SOURCE_RUN
TAG_CONDITION = "dava.condition"
TAG_TRIALS = "dava.trials"
TAG_LAYOUT_SEED = "dava.layout_seed"
# what was evaluated: a result is reused only for the same kind of policy (the expert's
# re-planning is newer than some stored expert results)
TAG_POLICY = "dava.policy"


@dataclass(frozen=True)
class Condition:
    """One generalisation test: the tool used, distractor tools, a relocation, the horizon's
    motion."""

    key: str
    label: str
    tool: str = TRAINED_TOOL
    distractors: tuple[str, ...] = ()
    relocate: bool = False

    @property
    def horizon_motion(self) -> str:
        return "consecutive" if self.relocate else MOTION


CONDITIONS: dict[str, Condition] = {
    **{f"tool:{t}": Condition(f"tool:{t}", f"untrained tool: {t}", tool=t)
       for t in TOOL_NAMES if t != TRAINED_TOOL},
    "distractors": Condition("distractors", f"distractors ({', '.join(DISTRACTORS)})",
                             distractors=DISTRACTORS),
    "relocation": Condition("relocation", "relocation after the drag", relocate=True),
}


def condition_layouts(cond: Condition, n: int, seed: int) -> list[Layout]:
    """``n`` seeded layouts of ``cond`` (the same for every model)."""
    offset = list(CONDITIONS).index(cond.key) if cond.key in CONDITIONS else 0
    layouts = sample_test_layouts(MOTION, n, seed=seed + offset, tool=cond.tool,
                                  distractors=cond.distractors)
    if cond.relocate:
        add_relocation(layouts, RELOCATE_STEP, seed=seed + 100 + offset)
    return layouts


def parse_conditions(keys: Sequence[str] | None) -> list[Condition]:
    if not keys:
        return list(CONDITIONS.values())
    unknown = [k for k in keys if k not in CONDITIONS]
    if unknown:
        raise ReportError(f"unknown condition(s) {unknown}; valid: {', '.join(CONDITIONS)}")
    return [CONDITIONS[k] for k in keys]


def policy_kind(model: str) -> str:
    """The ``dava.policy`` tag of a result: which policy the source run's model stands for."""
    return {tr.EXPERT: "expert-replan", tr.MEAN_PLAN: "mean-plan"}.get(model, "checkpoint")


def _policy(run: pd.Series, tmp: Path, tracking_uri: str) -> object:
    from dava_core.evaluation.expert_policy import ExpertPolicy
    from dava_core.evaluation.policy import load_policy
    from dava_core.experiments.evaluate_cli import download_checkpoint

    if run["model"] == tr.EXPERT:
        return ExpertPolicy(replan=True)
    if run["model"] == tr.MEAN_PLAN:  # the plans the source run replayed (its artifact)
        from dava_core.evaluation.mean_plan import PLAN_FILE, MeanPlanPolicy

        client = tr.connect(tracking_uri)
        try:
            local = tr.download_artifact(client, str(run["run_id"]), f"plans/{PLAN_FILE}",
                                         str(tmp / str(run["run_id"])))
        except Exception as exc:  # noqa: BLE001 - MlflowException or OSError: name the run
            raise ReportError(f"mean-plan run {run['run_id']} has no plans/{PLAN_FILE} "
                              f"artifact ({type(exc).__name__}); re-run its cell "
                              "(dava-train model=mean_plan)") from None
        return MeanPlanPolicy.load(local)
    ckpt = download_checkpoint(str(run["run_id"]), tmp / str(run["run_id"]),
                               tracking_uri=tracking_uri)
    return load_policy(ckpt)


def _reusable(client: tr.MlflowClient, exp_id: str, source: str, cond: Condition, trials: int,
              seed: int, kind: str) -> tuple[int, int, str, bool] | None:
    """(k, n, commit, dirty) of a FINISHED evaluation of this cell, if one exists."""
    f = (f"tags.`{TAG_SOURCE}` = '{source}' AND tags.`{TAG_CONDITION}` = '{cond.key}' AND "
         f"tags.`{TAG_TRIALS}` = '{trials}' AND tags.`{TAG_LAYOUT_SEED}` = '{seed}' AND "
         f"tags.`{TAG_POLICY}` = '{kind}' AND attributes.status = 'FINISHED'")
    for run in client.search_runs([exp_id], filter_string=f, max_results=1):
        m, tags = run.data.metrics, run.data.tags
        return (int(m[tr.success_metric(MOTION, "count")]),
                int(m[tr.success_metric(MOTION, "trials")]),
                tags.get(tr.TAG_GIT_COMMIT, "unknown"), tags.get(tr.TAG_GIT_DIRTY) != "false")
    return None


def evaluate_experiment(client: tr.MlflowClient, experiment: str, conditions: list[Condition],
                        trials: int, seed: int, progress: bool = True) -> pd.DataFrame:
    """One row per (source run, condition): model, seed, condition, k, n, the source run id,
    and the commit (and dirty flag) the evaluation ran at (a reused run's own)."""
    from dava_core.evaluation.rollout import default_horizon, evaluate

    used, _ = select_runs(load_runs(client, experiment))
    if used.empty:
        raise ReportError(f"experiment {experiment!r} has no FINISHED run with success metrics; "
                          "run `make table` first")
    target = tr.get_or_create_experiment(client, f"{experiment}-generalisation")
    source = tr.provenance_tags("dava-generalise")
    commit, dirty = source[tr.TAG_GIT_COMMIT], source[tr.TAG_GIT_DIRTY] == "true"
    rows = []
    # a reference replays the same policy at every seed: its first seed's run stands for all
    refs = used["model"].isin(tr.REFERENCES)
    used = pd.concat([used[~refs], used[refs].sort_values("seed").drop_duplicates("model")])
    with tempfile.TemporaryDirectory(prefix="dava-generalise-") as tmp:
        for run in used.itertuples():
            src = pd.Series(run._asdict())
            policy = None
            for cond in conditions:
                kind = policy_kind(str(run.model))
                done = _reusable(client, target, run.run_id, cond, trials, seed, kind)
                if done is None:
                    policy = policy or _policy(src, Path(tmp), client.tracking_uri)
                    res = evaluate(policy, condition_layouts(cond, trials, seed), MOTION,
                                   horizon=default_horizon(cond.horizon_motion),
                                   batch_size=trials, progress=progress)
                    k, n = res.counts()[MOTION]
                    out = client.create_run(target, run_name=f"{run.run_name}/{cond.key}", tags={
                        TAG_SOURCE: run.run_id, TAG_CONDITION: cond.key,
                        TAG_TRIALS: str(trials), TAG_LAYOUT_SEED: str(seed), TAG_POLICY: kind,
                        tr.TAG_MODEL: run.model, tr.TAG_SEED: str(run.seed),
                        **source,
                        "mlflow.note.content": f"source run {run.run_id} of {experiment!r}, "
                                               f"condition {cond.label}"})
                    tr.log_metrics(client, out.info.run_id,
                                   {**tr.success_metrics(res.counts()), **res.failure_metrics()})
                    cells.finish_run(client, out.info.run_id)
                    done = (k, n, commit, dirty)
                rows.append({"model": run.model, "seed": run.seed, "condition": cond.key,
                             "label": cond.label, "k": done[0], "n": done[1],
                             "source_run": run.run_id, "commit": done[2], "dirty": done[3]})
    return pd.DataFrame(rows)


def table_frame(results: pd.DataFrame) -> pd.DataFrame:
    """Rows = conditions, columns = models (Table I's order), cells ``k/n [lo, hi]`` (95%
    Wilson interval, percent; seeds pooled)."""
    from dava_core.experiments.report import columns

    labels = dict(columns())
    models = [m for m, _ in columns() if m in set(results["model"])]
    out: dict[str, list[str]] = {}
    conds = list(dict.fromkeys(results["label"]))
    for m in models:
        col = []
        for label in conds:
            sel = results[(results["model"] == m) & (results["label"] == label)]
            k, n = int(sel["k"].sum()), int(sel["n"].sum())
            lo, hi = wilson_interval(k, n)
            col.append(f"{k}/{n} [{lo:.0%}, {hi:.0%}]" if n else "-")
        out[labels.get(m, m)] = col
    return pd.DataFrame(out, index=pd.Index(conds, name="condition"))


def write_tables(results: pd.DataFrame, experiment: str, out: Path, trials: int, seed: int
                 ) -> tuple[Path, Path]:
    folder = Path(out) / tr._slug(experiment)
    folder.mkdir(parents=True, exist_ok=True)
    csv, md = folder / "generalisation.csv", folder / "generalisation.md"
    results.to_csv(csv, index=False)
    runs = results.drop_duplicates("source_run")
    # The commits the cells were evaluated at, from their runs (a reused run keeps its own).
    at = results.drop_duplicates(["commit", "dirty"])
    commits = ", ".join(f"`{r.commit}`{' (dirty)' if r.dirty else ''}" for r in at.itertuples())
    lines = [f"# Generalisation — experiment `{experiment}`", "",
             f"Dragging success, k/n closed-loop trials [95% Wilson interval], {trials} seeded "
             f"layouts per condition (seed {seed}, the same for every model). Written by "
             "`dava-generalise` (`dava_core.experiments.generalisation`, whose docstring defines "
             "the conditions); every cell is an MLflow run in "
             f"`{experiment}-generalisation` tagged with its source run.", "",
             _md_table(table_frame(results)), "",
             "## Provenance", "",
             *[f"- {r.model} seed {r.seed}: source run `{r.source_run}`"
               for r in runs.itertuples()],
             f"- evaluated at commit(s) {commits}", ""]
    md.write_text("\n".join(lines))
    return md, csv


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dava-generalise", description=__doc__.splitlines()[0])
    p.add_argument("--experiment", required=True, help="MLflow experiment of the Table I runs")
    p.add_argument("--conditions", nargs="+", metavar="KEY",
                   help=f"subset of: {', '.join(CONDITIONS)} (default: all)")
    p.add_argument("--trials", type=int, default=10, help="layouts per condition (10)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"layout seed ({DEFAULT_SEED})")
    p.add_argument("--out", type=Path, default=None, help="report root (default: <repo>/reports)")
    p.add_argument("--tracking-uri", default=None,
                   help="default: $MLFLOW_TRACKING_URI, else sqlite under the repo")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    a = p.parse_args(argv)
    try:
        if a.trials < 1:
            raise ReportError(f"--trials must be >= 1, got {a.trials}")
        conditions = parse_conditions(a.conditions)
        client = tr.connect(a.tracking_uri)
        results = evaluate_experiment(client, a.experiment, conditions, a.trials, a.seed,
                                      progress=not a.quiet)
        md, csv = write_tables(results, a.experiment, a.out or tr.repo_root() / "reports",
                               a.trials, a.seed)
    except (ReportError, tr.TrackingError, ValueError) as exc:
        print(f"dava-generalise: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-generalise: wrote {md} and {csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
