"""``dava-tune``'s command line: arguments, signals, one error line on bad input."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import optuna

from dava_core.experiments import tracking as tr

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, as in the Makefile
from .report import write_report
from .spec import PROG, TuneError, check_spec, load_spec
from .storage import default_storage, open_storage, safe_url
from .study import Tuner, best_trial
from .trial_config import compose, study_overrides


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog=PROG, description="Hyperparameter search with Optuna over the Hydra config "
        "(search space and budget in sweeps/tune_<name>.yaml). Re-run the same command to "
        "resume; run it on several machines with one --storage URL to work in parallel.")
    p.add_argument("tune", nargs="?", help="tune file: a name (smoke or tune_smoke -> "
                   "sweeps/tune_smoke.yaml) or a path")
    p.add_argument("--config-name", help="the tune file's name, as for Hydra apps "
                   "(tune_active_layered); instead of the positional argument")
    p.add_argument("overrides", nargs="*", help="Hydra overrides for every trial "
                   "(after the tune file's, before the tuned values), e.g. torch_threads=1")
    p.add_argument("--storage", help="Optuna storage URL (default: the tune file's, else "
                   "sqlite:///<repo>/optuna/<study>.db)")
    p.add_argument("--study", help="study name (default: the tune file's study)")
    p.add_argument("--n-trials", type=int, help="the study's total of finished trials "
                   "(default: the tune file's n_trials)")
    p.add_argument("--trials-this-run", type=int, help="run at most this many trials in this "
                   "process (e.g. a batch job's share), then stop")
    p.add_argument("--timeout", type=float, help="start no new trial after this many seconds")
    p.add_argument("--report-only", action="store_true",
                   help="only rewrite reports/<study>/ from the storage")
    return p.parse_intermixed_args(argv)  # overrides may follow the options


def run(argv: Sequence[str] | None = None) -> int:
    """``dava-tune``; returns the exit status (raises :class:`TuneError` on bad input)."""
    args = parse_args(argv)
    if bool(args.tune) == bool(args.config_name):
        raise TuneError("give the tune file once: `dava-tune NAME|PATH` or "
                        "`dava-tune --config-name tune_NAME`")
    spec = load_spec(args.tune or args.config_name)
    if args.study:
        spec.study = args.study
        check_spec(spec, "--study")
    if args.report_only:
        url = args.storage or spec.storage or default_storage(spec.study)
        db = tr.sqlite_path(url)
        if db is not None and not db.is_file():
            raise TuneError(f"no study {spec.study!r}: {db} does not exist")
        storage = open_storage(url, None)
        try:
            study = optuna.load_study(study_name=spec.study, storage=storage)
        except KeyError:
            raise TuneError(f"no study {spec.study!r} in {safe_url(url)}") from None
        base = compose(study_overrides(spec, args.overrides),
                       tr.repo_root() / "outputs" / "tune" / spec.study)
        files = write_report(study, Path(base.paths.reports_dir) / spec.study, spec, url)
        print(f"{PROG}: report at {files['md']}", file=sys.stderr)
        return 0
    tuner = Tuner(spec, args.overrides, storage=args.storage, n_trials=args.n_trials)
    try:
        counts = tuner.optimize(args.trials_this_run, args.timeout)
    except KeyboardInterrupt:
        tuner.interrupted()
        print(f"{PROG}: interrupted; re-run the same command to resume", file=sys.stderr)
        return 130
    finally:
        with contextlib.suppress(Exception):
            files = write_report(tuner.study, tuner.reports_dir, spec, tuner.url)
            tuner.client.log_artifacts(tuner.parent_id, str(tuner.reports_dir), "report")
    best = best_trial(tuner.study)
    print(f"{PROG}: {spec.study}: {counts['COMPLETE']} complete, {counts['PRUNED']} pruned, "
          f"{counts['FAIL']} failed of {spec.n_trials}; best "
          + (f"trial {best.number} = {best.value:.6g} {best.params}" if best else "none")
          + f"; report {files['md'] if 'files' in locals() else tuner.reports_dir}; "
          f"MLflow parent run {tuner.parent_id}", file=sys.stderr)
    return 1 if tuner.stopped_for_failures else 0


def _sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> None:
    """Console entry point: bad input -> one ``dava-tune: error:`` line, exit status 2."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _sigterm)  # fail the running trial, not leave it RUNNING
    try:
        status = run(argv)
    except TuneError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    raise SystemExit(status)


if __name__ == "__main__":
    main()
