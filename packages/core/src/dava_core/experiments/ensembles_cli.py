"""``dava-ensembles``: every model of an experiment as disjoint ensembles of its fits.

::

    dava-ensembles --experiment table1-quick32_target_e200 --size 3
        # nine seeds per model -> three ensembles of three (seeds 0-2, 3-5, 6-8) per model,
        # evaluated on the test layouts and tracked in table1-quick32_target_e200-ensemble3
        # with the expert and the blind reference; then:
    dava-report --experiment table1-quick32_target_e200-ensemble3
    dava-ensembles --experiment levers-quick --lever attention_target_e200 --size 3 \\
        --layout-set selection --track levers-quick
        # the lever's fits as ensembles, tagged attention_target_e200_ensemble3

An ensemble (``dava_core.evaluation.ensemble``) drives the robot with the mean of its members'
commands, each member with its own recurrent state. Ensembles that share no member are
independent samples of the recipe, so a table of them has seeds like a table of single fits:
each ensemble's seed is its smallest member seed. The members are an experiment's FINISHED
training runs (not evaluations of other runs), the newest per model and seed. Every group is
checked before the first trial; an ensemble already tracked (same model, members, layout set
and lever) is skipped, so an interrupted call resumes where it stopped, and a track experiment
that holds ensembles of the same model and seeds made of other fits is refused.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from dava_core.evaluation.layout_sets import LAYOUT_SETS
from dava_core.experiments import evaluate_cli
from dava_core.experiments import tracking as tr
from dava_core.experiments.evaluate_cli import EvalInputError
from dava_core.experiments.fits import FitSelectionError, newest_fits
from dava_core.experiments.report import ReportError, load_runs

PROG = "dava-ensembles"


def member_runs(runs: pd.DataFrame, lever: str | None = None) -> dict[str, list[tuple[int, str]]]:
    """``{model: [(seed, run_id), ...]}`` sorted by seed: the experiment's fits
    (:func:`dava_core.experiments.fits.newest_fits`); with ``lever``, only the runs tagged
    with it (without, fits of one model and seed under two levers are refused)."""
    ok = newest_fits(runs, lever)
    return {str(model): [(int(s), str(r)) for s, r in zip(group["seed"], group["run_id"],
                                                           strict=True)]
            for model, group in ok.groupby("model")}


def tracked_ensembles(runs: pd.DataFrame | None, layout_set: str, lever: str | None
                      ) -> dict[tuple[str, str], frozenset[str]]:
    """``{(model, "s0,s1,s2"): member run ids}`` of the FINISHED ensemble evaluations already
    in the track experiment on ``layout_set`` with tag ``lever`` (None: untagged)."""
    if runs is None:
        return {}
    done = runs[(runs["status"] == "FINISHED") & (runs["ensemble_seeds"] != "")
                & (runs["layout_set"] == layout_set) & (runs["lever"] == (lever or ""))]
    return {(str(m), str(s)): frozenset(str(src).split())
            for m, s, src in zip(done["model"], done["ensemble_seeds"], done["source_run"],
                                 strict=True)}


def check_track(done: dict[tuple[str, str], frozenset[str]], planned: dict[tuple[str, str],
                list[str]], track: str) -> None:
    """Refuse a track experiment that already holds an ensemble of the same model and seeds
    made of other fits (another sweep's, another commit's): the report would take the two as
    one cell's seeds, or the new one would be skipped as done."""
    clash = sorted(key for key, group in planned.items()
                   if key in done and done[key] != frozenset(group))
    if clash:
        model, seeds = clash[0]
        raise EvalInputError(
            f"{track!r} already holds {len(clash)} ensemble(s) of other fits with the same "
            f"model and seeds (first: {model} seeds {seeds}, members "
            f"{' '.join(sorted(r[:8] for r in done[clash[0]]))}); give another --track, or "
            "delete or rename those runs (the MLflow UI)")


def _dataset(client: tr.MlflowClient, run_ids: Sequence[str]) -> Path:
    paths = {client.get_run(r).data.params.get("data.path", "") for r in run_ids}
    if len(paths) != 1 or "" in paths:
        raise EvalInputError(f"the runs name {len(paths)} datasets ({sorted(paths)}); give "
                             "--data")
    return Path(paths.pop())


# the members' evaluation protocol, so that the ensembles are evaluated as their table's cells
PROTOCOL_PARAMS = ("eval.motions", "eval.trials_per_motion", "eval.seed", "eval.horizon_margin")


def member_protocol(client: tr.MlflowClient, run_ids: Sequence[str]) -> dict[str, str]:
    """The evaluation protocol the members were evaluated with, ``{eval.<key>: value}`` of
    :data:`PROTOCOL_PARAMS` as logged (a key no member logged is left out: dava-eval's
    default). Members that disagree are refused."""
    values: dict[str, set[str]] = {k: set() for k in PROTOCOL_PARAMS}
    for run_id in run_ids:
        params = client.get_run(run_id).data.params
        for k in PROTOCOL_PARAMS:
            if k in params:
                values[k].add(params[k])
    for k, v in values.items():
        if len(v) > 1:
            raise EvalInputError(f"the fits were evaluated with different {k} ({sorted(v)}); "
                                 "give --motions / --trials / --horizon, or --models")
    return {k: next(iter(v)) for k, v in values.items() if v}


def protocol_args(protocol: dict[str, str], args: argparse.Namespace) -> list[str]:
    """dava-eval's protocol arguments: the command line's, else the members' ``protocol``."""
    import json

    from dava_core.evaluation.rollout import default_horizon

    motions = args.motions or (json.loads(protocol["eval.motions"])
                               if "eval.motions" in protocol else None)
    out = ["--motions", *motions] if motions else []
    trials = args.trials if args.trials is not None else protocol.get("eval.trials_per_motion")
    out += ["--trials", str(trials)] if trials is not None else []
    out += ["--seed", protocol["eval.seed"]] if "eval.seed" in protocol else []
    if args.horizon:
        out += ["--horizon", *args.horizon]
    elif "eval.horizon_margin" in protocol and motions:
        margin = float(protocol["eval.horizon_margin"])
        out += ["--horizon", *(f"{m}={default_horizon(m, margin)}" for m in motions)]
    return out


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0])
    p.add_argument("--experiment", required=True, help="where the fits are (MLflow experiment)")
    p.add_argument("--size", type=int, required=True, metavar="K", help="members per ensemble")
    p.add_argument("--models", nargs="+", help="only these models (default: every model with "
                                               "fits in the experiment)")
    p.add_argument("--lever", help="only the fits tagged with this lever; the ensembles are "
                                   "tagged <lever>_ensemble<K>")
    p.add_argument("--layout-set", choices=LAYOUT_SETS, default="test",
                   help="the seeded layouts (test: the committed tables; default)")
    p.add_argument("--data", type=Path, help="the training dataset (default: the runs' "
                                             "data.path): seeds the selection set, and the "
                                             "blind reference's plans")
    p.add_argument("--track", help="experiment to record the ensembles in (default: "
                                   "<experiment>-ensemble<K>)")
    p.add_argument("--no-references", action="store_true",
                   help="do not add the expert and the blind reference to the track "
                        "experiment (default: added unless it has them on the layout set)")
    p.add_argument("--out", type=Path, default=Path("eval/ensembles"),
                   help="output folder: <out>/<model>/ensemble-s<seed>/ (eval/ensembles)")
    p.add_argument("--motions", nargs="+", help="as dava-eval's (default: the members' "
                                                "eval.motions)")
    p.add_argument("--trials", type=int, help="seeded layouts per motion (default: the members' "
                                              "eval.trials_per_motion)")
    p.add_argument("--horizon", nargs="+", metavar="[MOTION=]STEPS",
                   help="control steps per trial, as dava-eval's (default: from the members' "
                        "eval.horizon_margin)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1)")
    p.add_argument("--tracking-uri", help="MLflow store (default: the repo's sqlite file)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    track = args.track or f"{args.experiment}-ensemble{args.size}"
    lever = f"{args.lever}_ensemble{args.size}" if args.lever else None
    try:
        client = tr.RunCache(tr.connect(tr.resolve_tracking_uri(args.tracking_uri)))
        members = member_runs(load_runs(client, args.experiment), args.lever)
        if args.models:
            unknown = sorted(set(args.models) - set(members))
            if unknown:
                have = ", ".join(members) or "none"
                raise EvalInputError(f"--models {' '.join(unknown)}: no FINISHED fits in "
                                     f"{args.experiment!r} (it has: {have})")
            members = {m: members[m] for m in args.models}
        if not members:
            raise EvalInputError(f"{args.experiment!r} has no FINISHED fits"
                                 + (f" tagged {args.lever!r}" if args.lever else ""))
        groups = {m: evaluate_cli.ensemble_groups(client, [r for _, r in runs], args.size)
                  for m, runs in members.items()}
        for model_groups in groups.values():
            for g in model_groups:
                evaluate_cli.source_tags(client, g)  # one model, preset and dataset
        every = [r for runs in members.values() for _, r in runs]
        data = args.data or _dataset(client, every)
        protocol = protocol_args(member_protocol(client, every), args)
        if not data.is_file():
            raise EvalInputError(f"--data {data}: no such dataset file")
        try:
            tracked_runs = load_runs(client, track)
        except ReportError:  # a new experiment
            tracked_runs = None
        done = tracked_ensembles(tracked_runs, args.layout_set, lever)
        seeds = {m: {r: s for s, r in runs} for m, runs in members.items()}
        # (model, "s0,s1,s2") -> the ensemble's member runs, in the order they run
        planned = {(m, ",".join(str(seeds[m][r]) for r in g)): g
                   for m, model_groups in groups.items() for g in model_groups}
        check_track(done, planned, track)
    except (tr.TrackingError, EvalInputError, ReportError, FitSelectionError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    common = ["--layout-set", args.layout_set, "--data", str(data), "--videos", "0", "--quiet",
              "--threads", str(args.threads), "--track", track,
              *(["--tracking-uri", args.tracking_uri] if args.tracking_uri else []),
              *protocol,
              *(["--lever", lever] if lever else [])]
    for (model, label), group in planned.items():
        if (model, label) in done:
            print(f"{PROG}: {model} seeds {label}: skipped, already tracked in {track!r}",
                  file=sys.stderr)
            continue
        print(f"{PROG}: {model} seeds {label}", file=sys.stderr)
        out = args.out / model / f"ensemble-s{seeds[model][group[0]]}"
        status = evaluate_cli.evaluate_and_record(
            evaluate_cli.parse_args(["--run-id", *group, *common, "--out", str(out)]), client)
        if status:
            return status
    if not args.no_references:
        have = set() if tracked_runs is None else set(
            tracked_runs[(tracked_runs["status"] == "FINISHED")
                         & (tracked_runs["layout_set"] == args.layout_set)]["model"])
        for ref, source in ((tr.EXPERT, ["--expert"]), (tr.MEAN_PLAN, ["--mean-plan", str(data)])):
            if ref in have:
                continue
            print(f"{PROG}: reference {ref}", file=sys.stderr)
            status = evaluate_cli.evaluate_and_record(
                evaluate_cli.parse_args([*source, *common, "--out", str(args.out / ref)]),
                client)
            if status:
                return status
    # a lever's ensembles on the selection layouts: the lever table; else a Table I
    levers = lever is not None and args.layout_set == "selection"
    report = (f"dava-report --experiment {track}" + (" --levers" if levers else "")
              + (f" --layout-set {args.layout_set}"
                 if args.layout_set != ("selection" if levers else "test") else ""))
    print(f"{PROG}: done; the table: {report}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
