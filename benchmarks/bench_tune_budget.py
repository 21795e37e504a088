"""Trial budget with parallel workers: Optuna's MaxTrialsCallback against dava's BudgetStorage.

Two processes share one sqlite study and run a 0.3 s objective until the study holds N finished
trials. ``optuna.study.MaxTrialsCallback(N)`` stops a worker after a trial finishes once N are
done, so trials already started by the other worker run on: the total can exceed N.
:class:`dava_core.experiments.tune.storage.BudgetStorage` counts finished + live trials under a
file lock before creating one, so the total is exactly N. Prints, per method and repetition,
the finished trials; asserts nothing.

    python benchmarks/bench_tune_budget.py            # N = 6, 5 repetitions, ~40 s
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState

N_TRIALS = 6
REPEATS = 5
SLEEP_S = 0.3
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def objective(trial: optuna.Trial) -> float:
    x = trial.suggest_float("x", -1, 1)
    time.sleep(SLEEP_S)
    return x * x


def library_worker(url: str, start: mp.Event) -> None:
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    study = optuna.load_study(study_name="b", storage=url)
    start.wait()
    study.optimize(objective, callbacks=[optuna.study.MaxTrialsCallback(N_TRIALS,
                                                                        states=FINISHED)])


def dava_worker(url: str, start: mp.Event) -> None:
    from dava_core.experiments.tune.spec import BudgetReached
    from dava_core.experiments.tune.storage import open_storage

    optuna.logging.set_verbosity(optuna.logging.ERROR)
    storage = open_storage(url, heartbeat_s=None)
    study = optuna.load_study(study_name="b", storage=storage)
    storage.budget[study._study_id] = N_TRIALS
    start.wait()
    try:
        study.optimize(objective)
    except BudgetReached:
        pass


def run(worker, tmp: Path, k: int) -> int:
    url = f"sqlite:///{tmp / f'{worker.__name__}{k}.db'}"
    optuna.create_study(study_name="b", storage=url)
    start = mp.get_context("fork").Event()
    procs = [mp.get_context("fork").Process(target=worker, args=(url, start)) for _ in range(2)]
    for p in procs:
        p.start()
    time.sleep(1.0)
    start.set()
    for p in procs:
        p.join()
    study = optuna.load_study(study_name="b", storage=url)
    return sum(t.state in FINISHED for t in study.trials)


def main() -> int:
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    with tempfile.TemporaryDirectory() as d:
        for worker, label in ((library_worker, "optuna MaxTrialsCallback"),
                              (dava_worker, "dava BudgetStorage")):
            totals = [run(worker, Path(d), k) for k in range(REPEATS)]
            over = sum(t > N_TRIALS for t in totals)
            print(f"{label:26s} budget {N_TRIALS}, 2 workers: finished trials {totals} "
                  f"(over budget in {over}/{REPEATS})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
