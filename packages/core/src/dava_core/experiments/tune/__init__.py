"""``dava-tune``: hyperparameter search with Optuna (5.x) over the Hydra config tree.

::

    dava-tune active_layered                        # sweeps/tune_active_layered.yaml
    dava-tune sweeps/tune_smoke.yaml torch_threads=1 --n-trials 6
    dava-tune active_layered --storage postgresql://user@db/optuna     # one of several machines
    dava-tune active_layered --report-only          # rewrite reports/<study>/ from the storage

A tune file (``sweeps/tune_<name>.yaml``) holds the search space and the budget next to the
Hydra overrides they apply to (keys: :data:`TUNE_KEYS`; see ``sweeps/tune_active_layered.yaml``).
Every trial composes ``dava_core/conf/config.yaml`` with, in this order, the file's
``overrides``, the overrides given on the command line, and the trial's suggested values (one
``<key>=<value>`` override per entry of ``params``), validates it like ``dava-train`` and fits
it (:func:`dava_core.training.train.fit_model`). The objective is a validation metric logged by the
Lightning module (default ``val/loss_joint``, its value after the last validation) or, with
``objective: success/rate`` (or ``success/<motion>/rate``), the success rate of the rollout
protocol configured by the composed ``eval.*`` keys (keep it short: ``eval.trials_per_motion``).

Budget: ``n_trials`` is the study's TOTAL of finished trials, COMPLETE + PRUNED. Failed trials
(an exception, a non-finite objective, an interrupted process) do not count, so a re-run
replaces them; a process stops after ``max_consecutive_failures`` failures in a row (exit 1).
Re-running the same command resumes the study (``load_if_exists``) and runs only what is left;
a finished study runs nothing. Several processes, on one or several machines, can work on one
study through one storage URL (Optuna's RDB storage): before each new trial the storage counts
finished trials plus the live running ones of every process (:class:`BudgetStorage`), so the
study ends at exactly ``n_trials``. For sqlite the count and the trial's creation happen under
a file lock beside the database, which makes this exact for processes on one machine; on a
database server two processes creating a trial in the same few milliseconds can overshoot by
one (Optuna offers no transaction for it). A process killed with SIGKILL leaves its trial
RUNNING; its heartbeat (``heartbeat_s``) goes stale after two intervals, after which the trial
is failed and no longer counted as live. SIGTERM and Ctrl-C fail the running trial at once.

Pruning: :class:`PruningCallback` reports ``prune_metric`` (default: the objective when it is a
logged metric, else ``val/loss_joint``) after every validation epoch (``trial.report``, step =
epoch) and raises :class:`optuna.TrialPruned` when the configured pruner says so. A pruning
metric that improves in the other direction than the study (a loss under a maximised success
rate) is reported negated. optuna-integration's ``PyTorchLightningPruningCallback`` is not
used: it is not a dependency, and ours fails loudly on a missing metric instead of warning.

MLflow (through :func:`dava_core.experiments.tracking.connect`, the store of the composed
``tracking.uri``): one parent run ``tune-<study>`` in experiment ``experiment`` (default
``dava-tune``, so tuning does not mix into the report's experiments), shared by every process
of the study; each trial a nested run ``trial-<number>`` (tag ``mlflow.parentRunId``) with the
flattened trial config as params (the tuned keys among them), per-epoch ``train/*`` and
``val/*`` metrics, ``objective`` and the tags ``optuna.study``, ``optuna.trial_number`` and
``optuna.state``. Run status by Optuna state: COMPLETE -> FINISHED; PRUNED -> KILLED with
``optuna.state=PRUNED`` (and metric ``pruned_at_epoch``); FAIL -> FAILED (``dava.error``), or
KILLED with ``dava.interrupted=true`` when the process was interrupted. The parent gets the
study's settings as params, and after every trial the best value (metric ``best_value``,
step = finished trials), the best trial's params (tags ``best.<key>``, ``best_trial``) and
``best_params.json``; it is FINISHED once the budget is reached.

Reports: ``<paths.reports_dir>/<study>/``: ``trials.md`` and ``trials.csv`` (every trial:
number, state, value, params, epochs, duration, MLflow run), ``optimization_history.png``
and ``param_importances.png`` (fANOVA; needs two COMPLETE trials that differ in a parameter,
otherwise the summary says why it is missing).

Storage: ``storage`` in the tune file or ``--storage``; default
``sqlite:///<repo>/optuna/<study>.db`` (``$DAVA_HOME`` moves the repository root). A bad tune
file, an unknown parameter key, a search-space corner that fails the config checks, or a
storage that cannot be opened ends the command with one ``dava-tune: error:`` line and exit
status 2 before any trial.
"""

from .cli import main, parse_args, run
from .pruning import PruningCallback, rollout_objective
from .report import write_report
from .spec import (
    ATTR_EPOCHS,
    ATTR_PARENT,
    ATTR_RUN,
    ATTR_SPEC,
    ATTR_WORKER,
    ATTR_WORKERS,
    DEFAULT_EXPERIMENT,
    FINISHED,
    PARAM_TYPES,
    PROG,
    SUCCESS_RATE,
    TAG_INTERRUPTED,
    TAG_PARENT,
    TAG_STATE,
    TAG_STUDY,
    TAG_TRIAL,
    TAG_TUNE_FILE,
    TUNE_KEYS,
    BudgetReached,
    ParamSpec,
    TuneError,
    TuneSpec,
    check_spec,
    load_spec,
    make_pruner,
    make_sampler,
    tune_path,
)
from .storage import BudgetStorage, default_storage, open_storage, safe_url
from .study import Tuner, best_trial
from .trial_config import compose, merge_overrides, preflight, study_overrides

__all__ = [
    "ATTR_EPOCHS", "ATTR_PARENT", "ATTR_RUN", "ATTR_SPEC", "ATTR_WORKER", "ATTR_WORKERS",
    "DEFAULT_EXPERIMENT", "FINISHED", "PARAM_TYPES", "PROG", "SUCCESS_RATE", "TAG_INTERRUPTED",
    "TAG_PARENT", "TAG_STATE", "TAG_STUDY", "TAG_TRIAL", "TAG_TUNE_FILE", "TUNE_KEYS",
    "BudgetReached", "BudgetStorage", "ParamSpec", "PruningCallback", "TuneError", "TuneSpec",
    "Tuner", "best_trial", "check_spec", "compose", "default_storage", "load_spec", "main",
    "make_pruner", "make_sampler", "merge_overrides", "open_storage", "parse_args", "preflight",
    "rollout_objective", "run", "safe_url", "study_overrides", "tune_path", "write_report",
]
