"""``dava-eval``: closed-loop evaluation of a checkpoint (or the scripted expert) in MuJoCo.

::

    dava-eval --checkpoint outputs/.../checkpoints/last.ckpt --out eval/run0
    dava-eval --run-id 3f2a...          # downloads the run's last.ckpt from MLflow
    dava-eval --expert --out eval/expert                       # the reference column
    dava-eval --mean-plan data/quick.h5 --out eval/mean_plan   # the blind reference
    dava-eval --run-id 3f2a... --layout-set selection --data data/quick.h5   # choose levers here
    dava-eval --run-id 3f2a... --layout-set selection --data data/quick.h5 --joint-feedback 0.5 \
        --track levers-quick --lever joint_feedback_0.5   # an eval-time lever, as an MLflow run
    dava-eval --checkpoint last.ckpt --layouts held_out.yaml --motions dragging
    dava-eval --checkpoint last.ckpt --layouts rake.yaml   # written by dava-layouts --motion M:
                                                           # evaluated for M only
    dava-eval --checkpoint last.ckpt --layouts picking=a.yaml dragging=b.json
    dava-eval --run-id 3f2a... 8c1d... 77e0... --layout-set selection --data data/quick.h5 \
        --ensemble-reduce median     # several runs as one policy (evaluation/ensemble.py)
    dava-eval --run-id R0 R1 ... R8 --ensemble-size 3 --track levers-quick --lever L ...
        # nine runs as three disjoint ensembles of three (by seed: 0-2, 3-5, 6-8), one after
        # the other, each in <out>/ensemble-s<first seed>/ and tracked as its own run
    dava-eval --run-id R0 R1 R2 --each --layout-set selection --data data/quick32.h5 \
        --track levers-quick --lever L  # each run alone (<out>/<model>-s<seed>/, one run each):
                                        # a table's fits on the selection set as a baseline
    dava-eval --runs-of table1-quick32_target_e200 --models passive_layered fcn_attention \
        --fit-seeds 0 1 2 --each --layout-set selection --data data/quick32.h5 \
        --track levers-quick --lever attention_target_e200   # the same, by experiment and model
        # (the newest FINISHED fit per model and seed; --of-lever L: a lever's fits)

Writes ``<out>/trials.csv`` (one row per trial), ``<out>/metrics.json``
(``success/<motion>/{count,trials,rate}``), ``<out>/videos/<motion>_trial<k>.mp4`` for the
first ``--videos`` trials per motion and, with ``--record-states``, ``states_<motion>.npz``.
Every input (checkpoint, layout files, motions) is checked before the first trial runs; an
error prints one line and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dava_sim.layouts import MOTIONS, Layout, LayoutError, load_layout_set

from dava_core.evaluation.ensemble import REDUCTIONS
from dava_core.evaluation.layout_sets import LAYOUT_SETS, dataset_collection_seed, layout_set
from dava_core.evaluation.results import EvalResult
from dava_core.evaluation.rollout import JOINT_DIM, run_protocol

DEFAULT_SEED = 1000  # = eval.seed of the Hydra config (conf/eval/default.yaml)
CHECKPOINT_NAME = "last.ckpt"


class EvalInputError(ValueError):
    """Bad command-line input (layout spec, run id, options); the message says what to fix."""


def parse_layout_specs(specs: Sequence[str], motions: Sequence[str]
                       ) -> tuple[dict[str, list[Layout]], list[str]]:
    """``["FILE"]`` or ``["MOTION=FILE", ...]`` -> (layouts per motion, motions to evaluate).

    A file written by ``dava-layouts --motion M`` records M and is evaluated for M alone (the
    motions to evaluate shrink to those such files name); a file that records no motion serves
    every motion in ``motions``. Raises :class:`LayoutError` for a file that does not parse or
    holds a layout outside the workspace, :class:`EvalInputError` for a spec naming an unknown
    motion, a missing file, or a motion that contradicts the one the file records.
    """
    out: dict[str, list[Layout]] = {}
    recorded_only = True
    for spec in specs:
        motion, sep, file = spec.partition("=")
        if not sep:
            motion, file = "", spec
        if motion and motion not in MOTIONS:
            raise EvalInputError(f"--layouts {spec}: unknown motion {motion!r}; valid motions: "
                                 f"{', '.join(MOTIONS)}")
        path = Path(file)
        if not path.is_file():
            raise EvalInputError(f"--layouts {spec}: layout file {path} does not exist")
        try:
            layouts, recorded = load_layout_set(path)
        except LayoutError:
            raise
        except Exception as exc:  # noqa: BLE001 - YAML/JSON syntax errors, suffix errors
            raise LayoutError(f"layout file {path} cannot be read: {type(exc).__name__}: "
                              f"{exc}") from exc
        if recorded and motion and recorded != motion:
            raise EvalInputError(f"--layouts {spec}: layout file {path} holds {recorded} "
                                 f"layouts, not {motion}; pass {recorded}={path}")
        if recorded and not motion:
            if recorded not in motions:
                raise EvalInputError(f"--layouts {spec}: layout file {path} holds {recorded} "
                                     f"layouts, but the motions to evaluate are "
                                     f"{', '.join(motions)}; add {recorded} to the motions")
            motion = recorded
        recorded_only = recorded_only and not sep and bool(recorded)
        for m in ([motion] if motion else motions):
            out[m] = layouts
    if recorded_only:  # every file named its motion: evaluate just those
        return out, [m for m in motions if m in out]
    missing = [m for m in motions if m not in out]
    if missing:
        raise EvalInputError(f"--layouts gives no layouts for motion(s) {missing}; pass one "
                             "file for all motions or MOTION=FILE for each")
    return out, list(motions)


def download_checkpoint(run_id: str, dst: Path, artifact_path: str | None = None,
                        tracking_uri: str | None = None, client: Any = None) -> Path:
    """Fetch the checkpoint of MLflow run ``run_id`` into ``dst``; returns its local path.

    ``artifact_path`` None: the run's ``last.ckpt`` (searched through its artifact folders),
    else its only ``.ckpt``. ``client``: an open tracking client (default: one connected to
    ``tracking_uri``).
    """
    from mlflow.exceptions import MlflowException

    try:
        from dava_core.experiments import tracking
        client = client or tracking.connect(tracking.resolve_tracking_uri(tracking_uri))
        download = tracking.download_artifact
    except ImportError:  # orchestration helpers absent: a plain client on the given store
        from mlflow.tracking import MlflowClient
        client = client or MlflowClient(tracking_uri)
        download = MlflowClient.download_artifacts  # (client, run_id, path, dst), bar and all
    try:
        client.get_run(run_id)
        if artifact_path is None:
            artifact_path = _find_checkpoint(client, run_id)
        local = download(client, run_id, artifact_path, str(dst))
    except MlflowException as exc:
        raise EvalInputError(f"--run-id {run_id}: {exc.message}") from exc
    return Path(local)


def _find_checkpoint(client: Any, run_id: str) -> str:
    found: list[str] = []
    stack: list[str | None] = [None]
    while stack:
        for info in client.list_artifacts(run_id, stack.pop()):
            if info.is_dir:
                stack.append(info.path)
            elif info.path.endswith(".ckpt"):
                found.append(info.path)
    last = [p for p in found if Path(p).name == CHECKPOINT_NAME]
    if len(last) == 1 or (not last and len(found) == 1):
        return (last or found)[0]
    if not found:
        raise EvalInputError(f"--run-id {run_id}: the run has no .ckpt artifact")
    raise EvalInputError(f"--run-id {run_id}: several checkpoints {sorted(found)}; choose one "
                         "with --artifact-path")


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dava-eval", description=__doc__.split("\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, nargs="+",
                     help="Lightning checkpoint (.ckpt) of a model; several: run as an ensemble")
    src.add_argument("--run-id", nargs="+",
                     help="MLflow run whose checkpoint to evaluate; several: run as an ensemble")
    src.add_argument("--runs-of", metavar="EXPERIMENT",
                     help="the fits of EXPERIMENT (its newest FINISHED training run per model "
                          "and seed; narrowed by --models, --fit-seeds, --of-lever) in place of "
                          "--run-id's ids")
    src.add_argument("--expert", action="store_true", help="evaluate the scripted expert")
    src.add_argument("--mean-plan", type=Path, metavar="DATASET",
                     help="the blind reference: each motion's mean training command sequence "
                          "of DATASET (.h5), replayed open loop")
    p.add_argument("--ensemble-reduce", choices=REDUCTIONS, default="mean",
                   help="how an ensemble's commands are combined, joint by joint (mean)")
    p.add_argument("--ensemble-size", type=int, metavar="K",
                   help="split --run-id's runs, ordered by seed, into disjoint ensembles of K "
                        "and evaluate each (in <out>/ensemble-s<first seed>/; with --track, "
                        "one run each): the seeds of an ensemble lever")
    p.add_argument("--each", action="store_true",
                   help="evaluate every --run-id's run on its own, ordered by seed (in "
                        "<out>/<model>-s<seed>/; with --track, one run each): e.g. a table's "
                        "fits on the selection layouts as a lever's baseline")
    p.add_argument("--models", nargs="+", metavar="MODEL",
                   help="with --runs-of: these models' fits only (default: every model)")
    p.add_argument("--fit-seeds", nargs="+", type=int, metavar="SEED",
                   help="with --runs-of: these seeds only, each required for every model")
    p.add_argument("--of-lever", metavar="LEVER",
                   help="with --runs-of: the fits of this lever (tag dava.lever); needed where "
                        "the experiment holds fits of one model and seed under several levers")
    p.add_argument("--artifact-path", help="checkpoint path inside the run (default: last.ckpt)")
    p.add_argument("--tracking-uri", help="MLflow store (default: the repo's sqlite file)")
    p.add_argument("--layouts", nargs="+", metavar="[MOTION=]FILE",
                   help="layout file(s) (.yaml/.json) instead of the seeded layouts")
    p.add_argument("--layout-set", choices=LAYOUT_SETS, default="test",
                   help="the seeded layouts: test (the committed tables; default) or selection "
                        "(where levers are chosen; seeded by --data's collection seed)")
    p.add_argument("--data", type=Path, metavar="DATASET",
                   help="the training dataset whose collection seed seeds the selection set "
                        "(default: the --mean-plan dataset)")
    p.add_argument("--motions", nargs="+", default=list(MOTIONS), help=", ".join(MOTIONS))
    p.add_argument("--trials", type=int, default=30, help="seeded layouts per motion (30)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED,
                   help=f"evaluation layout seed ({DEFAULT_SEED}, as eval.seed)")
    p.add_argument("--horizon", nargs="+", metavar="[MOTION=]STEPS",
                   help="control steps per trial (default 72 / 72 / 144)")
    p.add_argument("--out", type=Path, default=Path("eval"), help="output folder (eval/)")
    p.add_argument("--videos", type=int, default=2, help="videos per motion (2)")
    p.add_argument("--batch-size", type=int, default=30, help="trials advanced together (30)")
    p.add_argument("--record-states", action="store_true", help="save LSTM states per step")
    p.add_argument("--device", default="cpu", help="torch device of the policy (cpu)")
    p.add_argument("--joint-feedback", type=float, default=1.0, metavar="A",
                   help="closed-loop input filter: the model sees A x measured joints + "
                        "(1 - A) x its previous command (1: the measured joints; default)")
    p.add_argument("--joint-input", choices=("measured", "held"), default="measured",
                   help="what the model sees as joints: the measured ones (default) or the "
                        "first step's at every step (held, as joint dropout trains it)")
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--track", metavar="EXPERIMENT",
                   help="also record the result as a FINISHED MLflow run in EXPERIMENT (model "
                        "and seed from --run-id's run, or the reference named), tagged with "
                        "--lever and the layout set, for dava-report --levers")
    p.add_argument("--lever", help="the lever this evaluation measures (tag dava.lever; "
                                   "with --track)")
    return p


def track_result(args: argparse.Namespace, result: EvalResult,
                 source: tuple[str, str, dict[str, str]] | None = None,
                 client: Any = None) -> str:
    """Record ``result`` as a FINISHED run of ``args.track`` (see ``--track``); its id.
    ``source``: :func:`source_tags` of ``args.run_id``, where the caller has it already;
    ``client``: an open tracking client (default: one connected to ``args.tracking_uri``)."""
    from dava_core.experiments import tracking as tr

    client = client or tr.connect(tr.resolve_tracking_uri(args.tracking_uri))
    model, seed, tags = ("expert", "0", {}) if args.expert else ("mean_plan", "0", {})
    if args.mean_plan is not None:  # the blind's plans are the dataset's: name it like a fit
        from dava_sim.dataset import array_checksum
        tags = {tr.TAG_DATASET_CHECKSUM: array_checksum(args.mean_plan)}
    if args.run_id:
        model, seed, tags = source or source_tags(client, args.run_id)
        if len(args.run_id) > 1:
            tags["dava.ensemble_reduce"] = args.ensemble_reduce
    elif args.checkpoint is not None:
        model, seed = "checkpoint", ""
        tags = {"dava.checkpoint": " ".join(str(c) for c in args.checkpoint)}
    exp = tr.get_or_create_experiment(client, args.track)
    run = client.create_run(exp, run_name=f"{model}-s{seed}/eval", tags={
        tr.TAG_MODEL: model, tr.TAG_SEED: seed, tr.TAG_LAYOUT_SET: args.layout_set,
        **tr.provenance_tags("dava-eval"),
        **({tr.TAG_LEVER: args.lever} if args.lever else {}), **tags})
    client.log_param(run.info.run_id, "eval.joint_feedback", str(args.joint_feedback))
    client.log_param(run.info.run_id, "eval.joint_input", str(args.joint_input))
    tr.log_metrics(client, run.info.run_id, {**result.metrics(), **result.failure_metrics()})
    for name in ("trials.csv", "metrics.json"):  # as a training run keeps them (lever tables)
        client.log_artifact(run.info.run_id, str(args.out / name), "eval")
    client.set_terminated(run.info.run_id, status="FINISHED")
    return str(run.info.run_id)


def source_tags(client: Any, run_ids: Sequence[str]) -> tuple[str, str, dict[str, str]]:
    """Model, seed and tags of a tracked evaluation of ``run_ids``' checkpoints.

    One run: its model and seed. An ensemble: the members' common model, the smallest member
    seed as the ensemble's seed (ensembles of disjoint seeds get distinct ones) and every
    member's seed in ``dava.ensemble_seeds``. Members of different models, presets or datasets
    are refused: the lever table would put the result in a row it does not belong to."""
    from mlflow.exceptions import MlflowException

    from dava_core.experiments import tracking as tr

    members = []
    for run_id in run_ids:
        try:
            members.append(client.get_run(run_id).data.tags)
        except MlflowException as exc:
            raise EvalInputError(f"--run-id {run_id}: {exc.message}") from exc
    keys = (tr.TAG_MODEL, tr.TAG_PRESET, tr.TAG_DATASET_CHECKSUM)
    for key in keys:
        values = sorted({m.get(key, "") for m in members})
        if len(values) > 1:
            raise EvalInputError(f"--run-id: the ensemble's runs differ in {key} ({values}); "
                                 "an ensemble is of one model, preset and dataset")
    seeds = [m.get(tr.TAG_SEED, "") for m in members]
    tags = {tr.TAG_PRESET: members[0].get(tr.TAG_PRESET, ""),
            tr.TAG_DATASET_CHECKSUM: members[0].get(tr.TAG_DATASET_CHECKSUM, ""),
            tr.TAG_SOURCE_RUN: " ".join(run_ids),
            # the commit(s) the checkpoints were trained at: a report of evaluations names them
            tr.TAG_SOURCE_COMMIT: " ".join(sorted({m.get(tr.TAG_GIT_COMMIT, "") for m in members
                                                   if m.get(tr.TAG_GIT_COMMIT)}))}
    seed = seeds[0]
    if len(run_ids) > 1:
        if len(set(seeds)) < len(seeds) or not all(s.lstrip("-").isdigit() for s in seeds):
            raise EvalInputError(f"--run-id: an ensemble's runs need distinct integer seeds, got "
                                 f"{seeds}")
        seed = str(min(int(s) for s in seeds))
        tags[tr.TAG_ENSEMBLE_SEEDS] = ",".join(sorted(seeds, key=int))
    return members[0].get(tr.TAG_MODEL, "unknown"), seed, tags


def _horizons(specs: Sequence[str] | None, motions: Sequence[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for spec in specs or ():
        motion, sep, value = spec.rpartition("=")
        try:
            steps = int(value)
        except ValueError:
            raise EvalInputError(f"--horizon {spec}: not an integer number of steps") from None
        if steps < 1:
            raise EvalInputError(f"--horizon {spec}: must be >= 1 step")
        if sep and motion not in MOTIONS:
            raise EvalInputError(f"--horizon {spec}: unknown motion {motion!r}")
        for m in ([motion] if sep else motions):
            out[m] = steps
    return out


def _load_model(args: argparse.Namespace, tmp: Path, client: Any = None
                ) -> tuple[Any, tuple[int, int]]:
    if args.expert:
        from dava_core.evaluation.expert_policy import ExpertPolicy
        return ExpertPolicy(), (64, 64)
    if args.mean_plan is not None:
        from dava_sim.dataset import DatasetError

        from dava_core.evaluation.mean_plan import MeanPlanPolicy
        try:
            return MeanPlanPolicy.from_dataset(args.mean_plan), (64, 64)
        except DatasetError as exc:
            raise EvalInputError(str(exc)) from None
    from dava_core.evaluation.ensemble import EnsemblePolicy
    from dava_core.evaluation.policy import load_policy
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    ckpts = list(args.checkpoint or ())
    if args.run_id:  # each run's checkpoint in a folder of its own: they share a file name
        ckpts = []
        for i, run_id in enumerate(args.run_id):
            (tmp / f"member{i}").mkdir()
            ckpts.append(download_checkpoint(run_id, tmp / f"member{i}", args.artifact_path,
                                             args.tracking_uri, client))
    members = [load_policy(c, device=args.device, joint_dim=JOINT_DIM,
                           joint_feedback=args.joint_feedback, joint_input=args.joint_input)
               for c in ckpts]
    if len(members) == 1:
        return members[0], members[0].image_size
    try:
        policy = EnsemblePolicy(members, reduce=args.ensemble_reduce)
    except ValueError as exc:
        raise EvalInputError(f"ensemble of {len(members)} checkpoints: {exc}") from None
    return policy, policy.image_size


def _collection_seed(args: argparse.Namespace) -> int:
    """The collection seed of ``--data`` (or the ``--mean-plan`` dataset): the selection set's."""
    from dava_sim.dataset import DatasetError

    data = args.data or args.mean_plan
    if data is None:
        raise EvalInputError(f"--layout-set {args.layout_set} is seeded by the training "
                             "dataset's collection seed: give --data DATASET (e.g. "
                             "data/quick.h5)")
    if not Path(data).is_file():
        raise EvalInputError(f"--data {data}: no such dataset file")
    try:
        return dataset_collection_seed(data)
    except DatasetError as exc:
        raise EvalInputError(f"--data {data}: {exc}") from None


def evaluate_from_args(args: argparse.Namespace, client: Any = None) -> EvalResult:
    """Check every input, then run the protocol (raises on bad input, before any trial).
    ``client``: an open tracking client for ``--run-id``'s checkpoints (default: a new one)."""
    unknown = [m for m in args.motions if m not in MOTIONS]
    if unknown:
        raise EvalInputError(f"unknown motion(s) {unknown}; valid motions: {', '.join(MOTIONS)}")
    if args.trials < 1 or args.batch_size < 1 or args.videos < 0:
        raise EvalInputError("--trials and --batch-size must be >= 1, --videos >= 0")
    sources = args.run_id or args.checkpoint or ()
    if len(set(map(str, sources))) < len(sources):
        raise EvalInputError("an ensemble's members must differ: a run or checkpoint is given "
                             "twice")
    if len(sources) > 1 and args.joint_feedback != 1.0:
        raise EvalInputError("--joint-feedback with an ensemble: each member would filter with "
                             "its own command, not the one sent; leave it at 1")
    if args.lever and not args.track:
        raise EvalInputError("--lever tags a tracked run: give --track EXPERIMENT too")
    if args.track and args.layouts:
        raise EvalInputError("--track records seeded layout sets only (--layout-set); a "
                             "--layouts file is not a set the lever table can compare")
    from dava_core.evaluation.policy import closed_loop_input_problem

    problem = closed_loop_input_problem(args.joint_feedback, args.joint_input,
                                        feedback_key="--joint-feedback",
                                        input_key="--joint-input")
    if problem:
        raise EvalInputError(problem)
    motions = list(args.motions)
    layouts = None
    if args.layouts and args.layout_set != "test":
        raise EvalInputError("--layouts replaces the seeded sets: give it or --layout-set, not "
                             "both")
    if args.layouts:
        layouts, motions = parse_layout_specs(args.layouts, motions)
    elif args.layout_set != "test":
        layouts = layout_set(args.layout_set, args.trials, motions, eval_seed=args.seed,
                             collection_seed=_collection_seed(args))
    horizons = _horizons(args.horizon, motions)
    with tempfile.TemporaryDirectory(prefix="dava-eval-") as tmp:
        policy, image_size = _load_model(args, Path(tmp), client)
    if args.mean_plan is not None:  # every asked motion needs its plan, before any trial
        missing = [m for m in motions if m not in policy.plans]
        if missing:
            raise EvalInputError(f"--mean-plan {args.mean_plan}: no training episodes of "
                                 f"{missing}; evaluate --motions "
                                 f"{' '.join(m for m in motions if m in policy.plans) or '...'}")
    return run_protocol(policy, args.seed, n_trials=args.trials, motions=motions,
                        layouts=layouts, horizons=horizons, batch_size=args.batch_size,
                        out_dir=args.out, videos_per_motion=args.videos,
                        record_states=args.record_states, progress=not args.quiet,
                        image_size=image_size)


def ensemble_groups(client: Any, run_ids: Sequence[str], size: int) -> list[list[str]]:
    """``run_ids`` ordered by their runs' seeds and cut into disjoint groups of ``size``:
    ensembles that share no member, so their results are independent samples."""
    if size < 2:
        raise EvalInputError(f"--ensemble-size {size}: an ensemble has at least 2 members "
                             "(--each evaluates every run on its own)")
    if len(run_ids) % size or not run_ids:
        raise EvalInputError(f"--ensemble-size {size}: give a multiple of {size} runs (got "
                             f"{len(run_ids)})")
    ordered = by_seed(client, run_ids)
    return [ordered[i:i + size] for i in range(0, len(ordered), size)]


def by_seed(client: Any, run_ids: Sequence[str]) -> list[str]:
    """``run_ids`` ordered by their runs' integer ``dava.seed`` tags (refused without one)."""
    from mlflow.exceptions import MlflowException

    from dava_core.experiments import tracking as tr

    seeds = {}
    for run_id in run_ids:
        try:
            seed = client.get_run(run_id).data.tags.get(tr.TAG_SEED, "")
        except MlflowException as exc:
            raise EvalInputError(f"--run-id {run_id}: {exc.message}") from exc
        if not seed.lstrip("-").isdigit():
            raise EvalInputError(f"--run-id {run_id}: no integer seed tag ({tr.TAG_SEED})")
        seeds[run_id] = int(seed)
    return sorted(run_ids, key=lambda r: seeds[r])


def runs_of(client: Any, experiment: str, models: Sequence[str] | None = None,
            seeds: Sequence[int] | None = None, lever: str | None = None) -> list[str]:
    """The run ids of ``experiment``'s fits (:func:`dava_core.experiments.fits.newest_fits`:
    FINISHED training runs, not tracked evaluations of another run's checkpoint, the newest
    per model and seed) of ``models`` and ``seeds`` (default: all) and of ``lever`` (``None``:
    any, but one per model and seed), ordered by model and seed. A requested model and seed
    without a fit, or one fitted under several levers with no ``lever``, is refused."""
    from dava_core.experiments.fits import FitSelectionError, newest_fits
    from dava_core.experiments.report import ReportError, load_runs

    what = f"--runs-of {experiment}" + (f" --of-lever {lever}" if lever is not None else "")
    try:
        fits = newest_fits(load_runs(client, experiment), lever, models, seeds,
                           lever_flag="--of-lever")
    except (ReportError, FitSelectionError) as exc:
        raise EvalInputError(f"{what}: {exc}") from None
    if fits.empty:
        raise EvalInputError(f"{what}: no finished fit")
    return [str(r) for r in fits["run_id"]]


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """dava-eval's command line as a namespace: what :func:`evaluate_and_record` takes."""
    args = _build_parser().parse_args(argv)
    if args.runs_of is None and (args.models or args.fit_seeds or args.of_lever is not None):
        _build_parser().error("--models, --fit-seeds and --of-lever narrow --runs-of; give it too")
    return args


def resolve_runs_of(args: argparse.Namespace, client: Any) -> argparse.Namespace:
    """``args`` with ``--runs-of``'s fits (read through ``client``) as ``run_id``."""
    ids = runs_of(client, args.runs_of, args.models, args.fit_seeds, args.of_lever)
    print(f"dava-eval: --runs-of {args.runs_of}: {len(ids)} fit(s) {' '.join(r[:8] for r in ids)}")
    return argparse.Namespace(**{**vars(args), "run_id": ids, "runs_of": None})


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.each and args.ensemble_size is not None:
        print("dava-eval: error: give --each or --ensemble-size, not both", file=sys.stderr)
        return 2
    client = None
    if args.runs_of is not None:
        from dava_core.experiments import tracking as tr
        try:
            client = tr.RunCache(tr.connect(tr.resolve_tracking_uri(args.tracking_uri)))
            args = resolve_runs_of(args, client)
        except (tr.TrackingError, EvalInputError) as exc:
            print(f"dava-eval: error: {exc}", file=sys.stderr)
            return 2
    if args.ensemble_size is None and not args.each:
        return evaluate_and_record(args, client)
    flag = "--each" if args.each else "--ensemble-size"
    if not args.run_id:
        print(f"dava-eval: error: {flag} splits --run-id's runs; give --run-id or --runs-of",
              file=sys.stderr)
        return 2
    from dava_core.experiments import tracking as tr
    try:  # every group is checked before the first trial runs
        client = client or tr.RunCache(tr.connect(tr.resolve_tracking_uri(args.tracking_uri)))
        groups = ([[r] for r in by_seed(client, args.run_id)] if args.each
                  else ensemble_groups(client, args.run_id, args.ensemble_size))
        named = [source_tags(client, group)[:2] for group in groups]
        twice = sorted({f"{m} seed {sd}" for m, sd in named if named.count((m, sd)) > 1})
        if twice:  # their results would overwrite each other's folder (and row)
            raise EvalInputError(f"--run-id: more than one run of {', '.join(twice)}")
    except (tr.TrackingError, EvalInputError) as exc:
        print(f"dava-eval: error: {exc}", file=sys.stderr)
        return 2
    for group, (model, seed) in zip(groups, named, strict=True):
        folder = f"{model}-s{seed}" if args.each else f"ensemble-s{seed}"
        sub = argparse.Namespace(**{**vars(args), "run_id": group, "out": args.out / folder})
        what = "run" if args.each else "ensemble of runs"
        print(f"dava-eval: {what} {' '.join(r[:8] for r in group)} ({model}, seed {seed})")
        status = evaluate_and_record(sub, client)
        if status:
            return status
    return 0


def evaluate_and_record(args: argparse.Namespace, client: Any = None) -> int:
    """Evaluate one policy (one run, an ensemble of runs, a checkpoint or a reference) as
    :func:`main` does, print its counts and, with ``args.track``, record it; the exit status.
    ``client``: an open tracking client to reuse (a caller that has read the runs already);
    default: one connected to ``args.tracking_uri`` where a run or ``--track`` needs it."""
    from dava_core.evaluation.policy import CheckpointError
    if args.track and client is None:  # the store must take the result: checked before trials
        from dava_core.experiments import tracking as tr
        try:
            client = tr.connect(tr.resolve_tracking_uri(args.tracking_uri))
        except tr.TrackingError as exc:
            print(f"dava-eval: error: --track {args.track}: {exc}", file=sys.stderr)
            return 2
    source = None
    if args.track and args.run_id:  # runs that cannot share a row are refused before any trial
        try:
            source = source_tags(client, args.run_id)
        except EvalInputError as exc:
            print(f"dava-eval: error: {exc}", file=sys.stderr)
            return 2
    try:
        result = evaluate_from_args(args, client)
    except (CheckpointError, LayoutError, EvalInputError) as exc:
        print(f"dava-eval: error: {exc}", file=sys.stderr)
        return 2
    for m, (k, n) in result.counts().items():
        print(f"{m:12s} {k:3d}/{n:<3d} ({k / n:.0%})")
    print(f"dava-eval: wrote {args.out / 'trials.csv'} and {args.out / 'metrics.json'} "
          f"({result.wall_s:.0f} s)")
    if args.track:
        from dava_core.experiments.tracking import TrackingError
        try:
            run_id = track_result(args, result, source, client)
        except TrackingError as exc:
            print(f"dava-eval: error: {exc} (the results above are in {args.out})",
                  file=sys.stderr)
            return 2
        print(f"dava-eval: recorded run {run_id} in experiment {args.track!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
