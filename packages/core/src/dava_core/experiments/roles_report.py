"""``dava-roles``: Table II (which head follows which target) for the models of an experiment.

::

    dava-roles --experiment table1-quick32          # after `make table`
    dava-roles --experiment table1-quick32 --data data/quick32.h5 --radius 0.1 --trials 30
    dava-roles --experiment levers-quick --lever attention_target_tool_e200 --data data/quick32.h5

For every run the Table I report uses (newest FINISHED run per model and seed,
:func:`dava_core.experiments.report.select_runs`) whose model has attention coordinates (the
four variants and FCN Attention's keypoints), the run's checkpoint is fetched from MLflow and
each head is assigned per motion type (:mod:`dava_core.analysis.attention_roles`) twice:
teacher-forced over the dataset's demonstrations (train and val; motion type from the phases),
and closed loop on ``--trials`` seeded test layouts per motion (the evaluation's, ``--seed``;
motion type from the simulator's tool contacts, :mod:`dava_core.evaluation.attention_record`).
Writes ``reports/<experiment>/attention_roles.csv`` (one row per run, source and head) and
``attention_roles.md`` (Table II's layout per model, the paper's assignment beside it, the
number of role-based heads, provenance). The dataset must be the one the runs trained on (its
checksum is compared with the runs' ``dava.dataset_checksum`` tag).

``--lever L``: the runs of lever ``L`` instead (tag ``dava.lever``, evaluated on the selection
layouts, as ``dava-report --levers`` reads them); their closed-loop trials run on the selection
layouts too (seeded by ``--data``'s collection seed), so nothing is measured on the test set,
and the report goes to ``reports/<experiment>-<lever>/``. A run that evaluated another run's
checkpoint (``dava-eval --track``) is read through that source run's checkpoint. """

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from dava_core.analysis.attention_roles import MOTION_TYPES, assign_roles, demo_motion_types
from dava_core.experiments import tracking as tr
from dava_core.experiments.report import (
    ReportError,
    _md_table,
    load_runs,
    select_runs,
    training_commits,
)

DEMOS = "demonstrations (teacher-forced)"


def closed_loop_source(layout_set: str) -> str:
    """The ``source`` column of the closed-loop rows: which layouts the trials ran on."""
    return f"closed loop ({layout_set} layouts)"


def has_heads(model: str) -> bool:
    """A registered model with attention heads (the references and Vanilla FCN have none)."""
    from dava_core.models.registry import model_info

    return model not in tr.REFERENCES and model_info(model).has_attention


def closed_loop_record(policy: object, layouts: dict[str, list], out: Path
                       ) -> tuple[list, list, list]:
    """Closed-loop trials of every motion of ``layouts`` (``{motion: layouts}``) with the
    attention record: (coords per trial, pseudo-episodes carrying the targets' projections,
    motion types per trial)."""
    import numpy as np
    from dava_sim.layouts import MOTIONS

    from dava_core.evaluation.attention_record import record_trials
    from dava_core.evaluation.rollout import default_horizon, evaluate

    coords, eps, types = [], [], []
    for motion in MOTIONS:
        path = out / f"record_{motion}.npz"
        evaluate(policy, layouts[motion], motion, horizon=default_horizon(motion),
                 batch_size=len(layouts[motion]), record_states=path, progress=False)
        with np.load(path) as rec:
            c, e, m = record_trials(rec, motion)
        coords += c
        eps += e
        types += m
    return coords, eps, types


def roles_layout_set(lever: str | None) -> str:
    """The layouts Table II's runs were evaluated on and its trials run on: the test set for
    a Table I experiment, the selection set for a lever's runs."""
    return "test" if lever is None else "selection"


def runs_for_roles(client: tr.MlflowClient, experiment: str, lever: str | None = None
                   ) -> pd.DataFrame:
    """The runs Table II reads: the Table I report's runs of ``experiment`` (test layouts),
    or with ``lever`` that lever's runs on the selection layouts; models with heads only.
    Column ``checkpoint_run``: the run holding the checkpoint (the source run of a tracked
    evaluation, else the run itself)."""
    runs = load_runs(client, experiment)
    if lever is not None:
        runs = runs[runs["lever"] == lever]
        if runs.empty:
            raise ReportError(f"experiment {experiment!r} has no run of lever {lever!r}; "
                              "dava-report --experiment ... --levers lists its levers")
    used, _ = select_runs(runs, roles_layout_set(lever))
    used = used[used["model"].map(has_heads)].reset_index(drop=True)
    if used.empty:
        if lever:
            raise ReportError(f"lever {lever!r} of {experiment!r} has no finished run of a model "
                              "with attention on the selection layouts; train one first "
                              f"(dava-train ... model=active_layered +lever={lever} "
                              "eval.layout_set=selection, sweeps/lever/README.md)")
        raise ReportError(f"experiment {experiment!r} has no finished run of a model with "
                          "attention; train one first (make table)")
    several = used[used["source_run"].astype(str).str.contains(" ")]
    if not several.empty:
        raise ReportError(f"runs {', '.join(several['run_id'])} evaluated ensembles; Table II "
                          "reads one checkpoint per run: use the members' lever")
    return used.assign(checkpoint_run=[s or r for s, r in
                                       zip(used["source_run"].astype(str), used["run_id"],
                                           strict=True)])


def roles_frame(client: tr.MlflowClient, experiment: str, data_path: Path,
                radius: float = 0.1, trials: int = 10, seed: int = 1000,
                lever: str | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(one row per run and head, the runs used) for ``experiment`` (or its ``lever``'s runs)
    on ``data_path``."""
    import dava_baselines  # noqa: F401  (registers the baselines)
    from dava_sim.dataset import array_checksum, read_dataset

    import dava_core.models.family  # noqa: F401  (registers the variants)
    from dava_core.analysis.attention_targets import NoAttentionError, teacher_forced_attention
    from dava_core.evaluation.layout_sets import dataset_collection_seed, layout_set
    from dava_core.evaluation.policy import ModelPolicy, load_module
    from dava_core.experiments.evaluate_cli import download_checkpoint

    if not data_path.is_file():
        raise ReportError(f"dataset {data_path} does not exist; pass --data with the file the "
                          "runs trained on (or run `make table`, which collects it)")
    used = runs_for_roles(client, experiment, lever)
    checksum = array_checksum(data_path)
    stale = used[used["dataset_checksum"].astype(str) != checksum]
    if not stale.empty:
        raise ReportError(f"dataset {data_path} is not the one runs "
                          f"{', '.join(stale['run_id'])} trained on (checksum differs); pass "
                          "--data with that file")
    data = read_dataset(data_path)
    set_name = roles_layout_set(lever)
    layouts = layout_set(set_name, trials, eval_seed=seed,
                         collection_seed=dataset_collection_seed(data_path)) if trials else {}
    eps = [ep for split in ("train", "val") for ep in data.splits.get(split, [])]
    types = [demo_motion_types(ep, data.phase_names) for ep in eps]
    frames = []
    with tempfile.TemporaryDirectory(prefix="dava-roles-") as tmp:
        for r in used.itertuples():
            ckpt = download_checkpoint(r.checkpoint_run, Path(tmp) / r.run_id,
                                       tracking_uri=client.tracking_uri)
            module = load_module(ckpt)
            try:
                coords, _ = teacher_forced_attention(module, eps)
            except NoAttentionError:
                continue
            table = assign_roles(coords, eps, types, radius=radius)
            f = table.frame(r.model, DEMOS)
            frames.append(f.assign(seed=r.seed, run_id=r.run_id, commit=r.commit))
            if trials:
                c, e, m = closed_loop_record(ModelPolicy(module), layouts, Path(tmp) / r.run_id)
                f = assign_roles(c, e, m, radius=radius).frame(r.model,
                                                               closed_loop_source(set_name))
                frames.append(f.assign(seed=r.seed, run_id=r.run_id, commit=r.commit))
    if not frames:
        raise ReportError(f"no run of {experiment!r} returned attention coordinates")
    return pd.concat(frames, ignore_index=True), used


def _model_table(rows: pd.DataFrame) -> pd.DataFrame:
    cols = {}
    for m in MOTION_TYPES:
        cols[f"{m} (ours)"] = [f"{t} ({d:.2f}, {s:.0%})" for t, d, s in
                               zip(rows[m], rows[f"{m}_median_dist"], rows[f"{m}_share_within"],
                                   strict=True)]
        cols[f"{m} (paper)"] = list(rows[f"paper_{m}"])
    cols["kind (ours)"] = list(rows["kind"])
    cols["kind (paper)"] = list(rows["paper_kind"])
    return pd.DataFrame(cols, index=pd.Index([f"head {h}" for h in rows["head"]], name="head"))


def write_roles(client: tr.MlflowClient, experiment: str, data_path: Path, out: Path,
                radius: float = 0.1, trials: int = 10, seed: int = 1000,
                lever: str | None = None) -> tuple[Path, Path]:
    """Write ``attention_roles.{md,csv}`` under ``out/<experiment>/`` (with ``lever``:
    ``out/<experiment>-<lever>/``); returns their paths."""
    frame, used = roles_frame(client, experiment, data_path, radius, trials, seed, lever)
    name = experiment if lever is None else f"{experiment}-{lever}"
    folder = Path(out) / tr._slug(name)
    folder.mkdir(parents=True, exist_ok=True)
    csv, md = folder / "attention_roles.csv", folder / "attention_roles.md"
    frame.to_csv(csv, index=False)
    title = f"experiment `{experiment}`" + (f", lever `{lever}`" if lever else "")
    lines = [f"# Attention roles (Table II) — {title}", "",
             "Per head and motion type (neutral/picking, dragging), the target it tracks, in the "
             "teacher-forced demonstrations and in closed-loop trials: the target with the "
             f"smallest median image distance (in brackets, and the share of steps within "
             f"{radius} of it), `none` when no "
             "target's median is within that radius. Head numbers are each model's own; "
             "compare patterns with the paper, not indices. Written by `dava-roles` "
             "(`dava_core.analysis.attention_roles`).", "",
             "| model | seed | source | role-based heads | appearance-based | following nothing |",
             "| --- | --- | --- | --- | --- | --- |"]
    groups = list(frame.groupby(["model", "seed", "source"], sort=False))
    for (model, seed, source), rows in groups:
        kinds = list(rows["kind"])
        lines.append(f"| {model} | {seed} | {source} | {kinds.count('role')} | "
                     f"{kinds.count('appearance')} | {kinds.count('-')} |")
    lines.append("")
    for (model, seed, source), rows in groups:
        lines += [f"## {model}, seed {seed}: {source}", "", _md_table(_model_table(rows)), ""]
    commits = training_commits(used)
    sources = dict(zip(used["run_id"], used["checkpoint_run"], strict=True))
    runs = frame.drop_duplicates("run_id")
    lines += ["## Provenance", "",
              *[f"- {r.model} seed {r.seed}: MLflow run `{r.run_id}`"
                + (f" (evaluates the checkpoint of run `{sources[r.run_id]}`)"
                   if sources.get(r.run_id, r.run_id) != r.run_id else "")
                for r in runs.itertuples()],
              f"- checkpoints trained at commit(s): {', '.join(f'`{c}`' for c in commits)}",
              f"- dataset: `{tr.workspace_label(data_path)}`", ""]
    md.write_text("\n".join(lines))
    return md, csv


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dava-roles", description=__doc__.splitlines()[0])
    p.add_argument("--experiment", required=True, help="MLflow experiment name")
    p.add_argument("--data", type=Path, default=None,
                   help="the dataset the runs trained on (default: <repo>/data/tooluse.h5)")
    p.add_argument("--out", type=Path, default=None, help="report root (default: <repo>/reports)")
    p.add_argument("--radius", type=float, default=0.1, help="image units (0.1)")
    p.add_argument("--trials", type=int, default=10,
                   help="closed-loop trials per motion (10; 0: demonstrations only)")
    p.add_argument("--seed", type=int, default=1000, help="test-layout seed (1000, as eval.seed)")
    p.add_argument("--lever", help="the runs of this lever (tag dava.lever) on the selection "
                                   "layouts, whose trials run there too (default: the Table I "
                                   "runs, test layouts)")
    p.add_argument("--tracking-uri", default=None,
                   help="default: $MLFLOW_TRACKING_URI, else sqlite under the repo")
    a = p.parse_args(argv)
    try:
        if not a.radius > 0:
            raise ReportError(f"--radius must be > 0, got {a.radius}")
        if a.trials < 0:
            raise ReportError(f"--trials must be >= 0, got {a.trials}")
        client = tr.connect(a.tracking_uri)
        md, csv = write_roles(client, a.experiment,
                              a.data or tr.repo_root() / "data" / "tooluse.h5",
                              a.out or tr.repo_root() / "reports", a.radius, a.trials, a.seed,
                              a.lever)
    except (ReportError, tr.TrackingError, ValueError) as exc:
        print(f"dava-roles: error: {exc}", file=sys.stderr)
        return 2
    print(f"dava-roles: wrote {md} and {csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
