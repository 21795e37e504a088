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
it (:func:`dava_core.train.fit_model`). The objective is a validation metric logged by the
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

MLflow (through :func:`dava_core.tracking.connect`, the store of the composed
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

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import RDBStorage
from optuna.trial import FrozenTrial, TrialState

from dava_core import config as dc
from dava_core import tracking as tr
from dava_core.pipeline import evaluate_from_config, fit_from_config, policy_from_config

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no cross-process lock
    fcntl = None  # type: ignore[assignment]

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering, as in the Makefile

PROG = "dava-tune"
TUNE_PREFIX = "tune_"
DEFAULT_EXPERIMENT = "dava-tune"
STORAGE_DIR = "optuna"  # default storage: sqlite:///<repo>/optuna/<study>.db
FINISHED: tuple[TrialState, ...] = (TrialState.COMPLETE, TrialState.PRUNED)
SUCCESS_RATE = "success/rate"  # the mean over eval.motions of success/<motion>/rate

TAG_PARENT = "mlflow.parentRunId"
TAG_STUDY = "optuna.study"
TAG_TRIAL = "optuna.trial_number"
TAG_STATE = "optuna.state"
TAG_INTERRUPTED = "dava.interrupted"
TAG_TUNE_FILE = "dava.tune_file"
ATTR_SPEC = "dava.spec"  # study user attr: what defines the study (checked on resume)
ATTR_WORKERS = "dava.worker_starts"  # study user attr: processes started (sampler seeds)
ATTR_PARENT = "dava.mlflow_parent"  # study user attr prefix: parent run id per MLflow store
ATTR_RUN = "mlflow_run_id"  # trial user attr
ATTR_EPOCHS = "epochs"  # trial user attr: epochs trained
ATTR_WORKER = "worker"  # trial user attr: which process (0, 1, ... in start order) ran it

TUNE_KEYS = ("study", "storage", "n_trials", "direction", "objective", "prune_metric",
             "sampler", "pruner", "overrides", "params", "experiment", "heartbeat_s",
             "max_consecutive_failures")
PARAM_TYPES = ("float", "int", "categorical")


class TuneError(dc.ConfigError):
    """Bad tune input (file, parameter, storage); the message names the key and the fix."""


class BudgetReached(Exception):
    """Raised by :class:`BudgetStorage` instead of creating a trial past the study's total."""


# --- the tune file ------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamSpec:
    """One tuned config key. ``key`` is a Hydra override key (``trainer.lr``, ``model.heads``,
    or a config group such as ``model``), used as the Optuna parameter name too."""

    key: str
    type: str
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple[Any, ...] = ()

    @classmethod
    def parse(cls, key: str, raw: Any, where: str) -> ParamSpec:
        if not isinstance(raw, Mapping):
            raise TuneError(f"{where}: params.{key} must be a mapping such as "
                            "{type: float, low: 1e-4, high: 1e-2, log: true}")
        allowed = {"type", "low", "high", "log", "step", "choices"}
        extra = sorted(set(raw) - allowed)
        if extra:
            raise TuneError(f"{where}: params.{key} has unknown field(s) {extra}; "
                            f"fields: {', '.join(sorted(allowed))}")
        kind = raw.get("type")
        if kind not in PARAM_TYPES:
            raise TuneError(f"{where}: params.{key}.type is {kind!r}; use one of "
                            f"{', '.join(PARAM_TYPES)}")
        if kind == "categorical":
            choices = raw.get("choices")
            if not isinstance(choices, Sequence) or isinstance(choices, str) or not choices:
                raise TuneError(f"{where}: params.{key} (categorical) needs a non-empty "
                                "choices list")
            return cls(key, kind, choices=tuple(_choice(c) for c in choices))
        low, high = raw.get("low"), raw.get("high")
        number = (int,) if kind == "int" else (int, float)
        if not all(isinstance(v, number) and not isinstance(v, bool) for v in (low, high)):
            raise TuneError(f"{where}: params.{key} ({kind}) needs numeric low and high, got "
                            f"low={low!r} high={high!r}")
        assert low is not None and high is not None
        if low > high:
            raise TuneError(f"{where}: params.{key}: low={low} is above high={high}")
        log = bool(raw.get("log", False))
        if log and low <= 0:
            raise TuneError(f"{where}: params.{key}: a log scale needs low > 0, got {low}")
        step = raw.get("step")
        if step is not None and log:
            raise TuneError(f"{where}: params.{key}: step and log cannot be combined")
        return cls(key, kind, low=low, high=high, log=log, step=step)

    def suggest(self, trial: optuna.Trial) -> Any:
        if self.type == "float":
            return trial.suggest_float(self.key, float(self.low), float(self.high),  # type: ignore[arg-type]
                                       log=self.log, step=self.step)
        if self.type == "int":
            return trial.suggest_int(self.key, int(self.low), int(self.high),  # type: ignore[arg-type]
                                     log=self.log, step=int(self.step or 1))
        return trial.suggest_categorical(self.key, list(self.choices))

    def corners(self) -> list[Any]:
        """The values a pre-flight check composes: the bounds, or every choice."""
        if self.type == "categorical":
            return list(self.choices)
        return [self.low, self.high] if self.low != self.high else [self.low]

    def override(self, value: Any) -> str:
        return f"{self.key}={_override_value(value)}"

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["choices"] = list(self.choices)
        return {k: v for k, v in d.items() if v not in (None, (), [], False) or k == "log"}


def _choice(value: Any) -> Any:
    """Optuna's categorical choices are None/bool/int/float/str: a list choice (e.g. a layer
    list) becomes its Hydra override text ``[16,16]``."""
    if isinstance(value, list | tuple):
        return "[" + ",".join(_override_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        raise TuneError(f"categorical choice {value!r}: mappings are not supported")
    return value


def _override_value(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple):
        return _choice(value)
    return str(value)


@dataclass
class TuneSpec:
    """A parsed ``sweeps/tune_<name>.yaml``."""

    name: str
    path: Path
    study: str
    params: list[ParamSpec]
    n_trials: int = 20
    storage: str | None = None
    direction: str = "minimize"
    objective: str = tr.VAL_LOSS_JOINT
    prune_metric: str | None = None  # None: the objective if logged, else val/loss_joint
    sampler: dict[str, Any] = field(default_factory=lambda: {"name": "TPESampler", "seed": 0})
    pruner: dict[str, Any] | None = field(default_factory=lambda: {"name": "MedianPruner"})
    overrides: list[str] = field(default_factory=list)
    experiment: str = DEFAULT_EXPERIMENT
    heartbeat_s: int = 60
    max_consecutive_failures: int = 3

    @property
    def rollout_objective(self) -> bool:
        return self.objective.startswith("success/")

    @property
    def pruning_metric(self) -> str:
        if self.prune_metric:
            return self.prune_metric
        return tr.VAL_LOSS_JOINT if self.rollout_objective else self.objective

    @property
    def prune_sign(self) -> float:
        """+1, or -1 when the pruning metric is a loss under a maximised objective."""
        metric_dir = "maximize" if self.pruning_metric.startswith("success/") else "minimize"
        return 1.0 if metric_dir == self.direction else -1.0

    def identity(self) -> dict[str, Any]:
        """What defines the study: checked when a study is resumed (the budget, sampler and
        pruner may change between runs)."""
        return {"direction": self.direction, "objective": self.objective,
                "prune_metric": self.pruning_metric, "overrides": list(self.overrides),
                "params": [p.to_dict() for p in self.params]}


def tune_path(name_or_path: str) -> Path:
    """A tune file by path, or by name: ``smoke`` -> ``sweeps/tune_smoke.yaml``."""
    p = Path(name_or_path).expanduser()
    if p.suffix in (".yaml", ".yml") or os.sep in name_or_path:
        if p.is_file():
            return p.resolve()
        raise TuneError(f"tune file {p} does not exist")
    sweeps = dc.sweeps_dir()
    name = name_or_path[len(TUNE_PREFIX):] if name_or_path.startswith(TUNE_PREFIX) else \
        name_or_path
    f = sweeps / f"{TUNE_PREFIX}{name}.yaml"
    if f.is_file():
        return f
    known = sorted(x.stem[len(TUNE_PREFIX):] for x in sweeps.glob(f"{TUNE_PREFIX}*.yaml"))
    raise TuneError(f"unknown tune file {name_or_path!r} (no {f}); known: "
                    f"{', '.join(known) or 'none'}; or give a path to a .yaml file")


def load_spec(name_or_path: str) -> TuneSpec:
    """Parse and check a tune file; raises :class:`TuneError` naming the key."""
    from omegaconf import OmegaConf

    path = tune_path(name_or_path)
    where = str(path)
    try:
        raw = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    except Exception as exc:  # a YAML syntax error
        raise TuneError(f"{where}: cannot be read ({exc})") from None
    if not isinstance(raw, dict):
        raise TuneError(f"{where}: must be a mapping with keys {', '.join(TUNE_KEYS)}")
    unknown = sorted(set(raw) - set(TUNE_KEYS))
    if unknown:
        raise TuneError(f"{where}: unknown key(s) {unknown}; keys: {', '.join(TUNE_KEYS)}")
    params = raw.get("params")
    if not isinstance(params, dict) or not params:
        raise TuneError(f"{where}: params must map config keys to search spaces, e.g. "
                        "params: {trainer.lr: {type: float, low: 1e-4, high: 1e-2, log: true}}")
    name = path.stem[len(TUNE_PREFIX):] if path.stem.startswith(TUNE_PREFIX) else path.stem
    spec = TuneSpec(name=name, path=path, study=str(raw.get("study") or name),
                    params=[ParamSpec.parse(str(k), v, where) for k, v in params.items()])
    for key in ("n_trials", "storage", "direction", "objective", "prune_metric", "sampler",
                "pruner", "overrides", "experiment", "heartbeat_s", "max_consecutive_failures"):
        if key in raw and (raw[key] is not None or key in ("storage", "pruner",
                                                           "prune_metric")):
            setattr(spec, key, raw[key])
    check_spec(spec, where)
    return spec


def check_spec(spec: TuneSpec, where: str = "tune") -> None:
    if not isinstance(spec.n_trials, int) or isinstance(spec.n_trials, bool) or \
            spec.n_trials < 1:
        raise TuneError(f"{where}: n_trials must be a positive integer (the study's total of "
                        f"finished trials), got {spec.n_trials!r}")
    if spec.direction not in ("minimize", "maximize"):
        raise TuneError(f"{where}: direction must be minimize or maximize, "
                        f"got {spec.direction!r}")
    if spec.rollout_objective and spec.objective != SUCCESS_RATE:
        parts = spec.objective.split("/")
        if len(parts) != 3 or parts[1] not in tr.MOTIONS or parts[2] != "rate":
            raise TuneError(f"{where}: objective {spec.objective!r}: a rollout objective is "
                            f"{SUCCESS_RATE} or success/<motion>/rate, motions "
                            f"{', '.join(tr.MOTIONS)}")
    if not spec.objective.startswith(("val/", "train/", "success/")):
        raise TuneError(f"{where}: objective {spec.objective!r}: use a logged metric "
                        f"(val/<loss>, e.g. {tr.VAL_LOSS_JOINT}) or {SUCCESS_RATE}")
    if not spec.pruning_metric.startswith(("val/", "train/")):
        raise TuneError(f"{where}: prune_metric {spec.pruning_metric!r}: pruning needs a "
                        "per-epoch metric (val/<loss> or train/<loss>)")
    if not isinstance(spec.overrides, list) or not all(isinstance(o, str)
                                                       for o in spec.overrides):
        raise TuneError(f"{where}: overrides must be a list of Hydra overrides "
                        "such as [experiment=quick, model=active_layered]")
    if not isinstance(spec.heartbeat_s, int) or spec.heartbeat_s < 1:
        raise TuneError(f"{where}: heartbeat_s must be a positive integer of seconds")
    if not isinstance(spec.max_consecutive_failures, int) or spec.max_consecutive_failures < 1:
        raise TuneError(f"{where}: max_consecutive_failures must be a positive integer")
    if not spec.study or any(c in spec.study for c in "/\\ "):
        raise TuneError(f"{where}: study {spec.study!r} must be a non-empty name without "
                        "spaces or slashes (it names reports/<study>/)")
    make_sampler(spec.sampler, 0, where)
    make_pruner(spec.pruner, where)


def _factory(kind: str, module: Any, conf: Mapping[str, Any] | None, where: str) -> Any:
    if conf is None:
        return None
    if not isinstance(conf, Mapping) or "name" not in conf:
        raise TuneError(f"{where}: {kind} must be a mapping with a name, e.g. "
                        f"{{name: {'TPESampler' if kind == 'sampler' else 'MedianPruner'}}}")
    kwargs = {k: v for k, v in conf.items() if k != "name"}
    names = [n for n in dir(module) if n[0].isupper() and not n.startswith("Base")]
    cls = getattr(module, str(conf["name"]), None)
    if cls is None or str(conf["name"]) not in names:
        raise TuneError(f"{where}: unknown {kind} {conf['name']!r}; Optuna's: "
                        f"{', '.join(sorted(names))}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise TuneError(f"{where}: {kind} {conf['name']}: {exc}") from None


def make_sampler(conf: Mapping[str, Any], seed_offset: int, where: str = "tune") -> Any:
    """The configured sampler; its ``seed`` (if any) plus ``seed_offset``, so re-runs and
    parallel workers do not repeat each other's random start-up samples."""
    conf = dict(conf or {"name": "TPESampler"})
    if conf.get("seed") is not None:
        conf["seed"] = int(conf["seed"]) + seed_offset
    return _factory("sampler", optuna.samplers, conf, where)


def make_pruner(conf: Mapping[str, Any] | None, where: str = "tune") -> Any:
    """The configured pruner; ``null`` -> no pruning (NopPruner)."""
    return _factory("pruner", optuna.pruners, conf, where) or optuna.pruners.NopPruner()


# --- composing trial configs ------------------------------------------------------------------


def _override_key(o: str) -> str:
    return o.split("=", 1)[0].lstrip("+~")


def merge_overrides(*lists: Sequence[str]) -> list[str]:
    """Concatenate override lists; a later override of the same key replaces an earlier one
    (Hydra rejects two values for a config group)."""
    out: dict[str, str] = {}
    for lst in lists:
        for o in lst:
            key = _override_key(o)
            out.pop(key, None)
            out[key] = o
    return list(out.values())


def compose(overrides: Sequence[str], output_dir: Path) -> Any:
    """Compose ``config`` with ``overrides`` as ``dava-train`` would, with
    ``${hydra:runtime.output_dir}`` = ``output_dir``; returns the resolved config without
    the ``hydra`` node. Raises :class:`TuneError` on a composition error."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    try:
        with initialize_config_module(dc.CONF_MODULE, version_base="1.3"):
            cfg = hydra_compose("config", list(overrides), return_hydra_config=True)
        cfg.hydra.runtime.output_dir = str(output_dir)
        HydraConfig.instance().set_config(cfg)
        plain = OmegaConf.masked_copy(cfg, [str(k) for k in cfg if k != "hydra"])
        OmegaConf.resolve(plain)
    except (HydraException, OmegaConfBaseException) as exc:
        lines = [ln.strip() for ln in str(exc).strip().splitlines() if ln.strip()]
        cause = str(exc.__cause__ or "").strip().splitlines()
        why = " ".join([*lines[:1], *cause[:1]]) or type(exc).__name__
        raise TuneError(f"cannot compose the config with {list(overrides)}: {why}") from None
    return plain


def preflight(spec: TuneSpec, extra: Sequence[str], out: Path, check_dataset: bool = True
              ) -> Any:
    """Before any trial: every tuned key exists and every bound / choice gives a valid config
    (:func:`dava_core.config.validate`, the dataset too unless ``check_dataset`` is false).
    Returns the base config."""
    base_overrides = merge_overrides(spec.overrides, extra)
    base = compose(base_overrides, out)
    what = f"the base config ({spec.path.name} overrides + command line)"
    _validate(base, what, check_dataset=False)
    for p in spec.params:
        for value in p.corners():
            o = p.override(value)
            try:
                cfg = compose(merge_overrides(base_overrides, [o]), out)
            except TuneError as exc:
                raise TuneError(f"params.{p.key}: {o} does not apply "
                                f"({str(exc).split(': ', 1)[-1]}); the key must be a key of "
                                "the composed config (e.g. trainer.lr, model.heads, "
                                "data.batch_size) or a config group (model)") from None
            _validate(cfg, f"params.{p.key}: {o}", check_dataset=False)
    if check_dataset:
        _validate(base, what)  # the dataset last: a wrong key is named even without data
    if spec.rollout_objective and spec.objective != SUCCESS_RATE:
        motion = spec.objective.split("/")[1]
        if motion not in base.eval.motions:
            raise TuneError(f"objective {spec.objective}: {motion} is not in eval.motions "
                            f"{list(base.eval.motions)}")
    return base


def _validate(cfg: Any, what: str, check_dataset: bool = True) -> None:
    try:
        dc.validate(cfg, check_dataset=check_dataset)
    except dc.ConfigError as exc:
        raise TuneError(f"{what}: {exc}") from None
    if cfg.model.name == dc.EXPERT:
        raise TuneError(f"{what}: model=expert has nothing to tune (it is not trained)")


# --- storage ----------------------------------------------------------------------------------


def default_storage(study: str, root: Path | None = None) -> str:
    """``sqlite:///<repo>/optuna/<study>.db``."""
    return f"sqlite:///{(root or tr.repo_root()) / STORAGE_DIR / f'{study}.db'}"


def safe_url(url: str) -> str:
    """The storage URL without a password (for tags, reports and messages)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split("@")[-1] if "@" in url else url


class _Lock:
    """A cross-process file lock beside a sqlite database (a thread lock otherwise)."""

    def __init__(self, db: Path | None) -> None:
        self._path = db.with_name(db.name + ".lock") if db is not None else None
        self._thread = threading.RLock()

    @contextlib.contextmanager
    def __call__(self) -> Iterator[None]:
        with self._thread:
            if self._path is None or fcntl is None:
                yield
                return
            with open(self._path, "a") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX)
                try:
                    yield
                finally:
                    fcntl.flock(fh, fcntl.LOCK_UN)


class BudgetStorage(RDBStorage):
    """An RDBStorage that refuses (:class:`BudgetReached`) to create a new trial once the
    study's finished trials (COMPLETE + PRUNED) plus the live running ones reach the budget.
    Live = RUNNING and not heartbeat-stale. Count and creation happen under :attr:`lock`.

    (Optuna's ``_CachedStorage`` creates trials through ``_create_new_trial``; both entry
    points are guarded.)"""

    def __init__(self, url: str, *, lock: _Lock, **kwargs: Any) -> None:
        self.lock = lock
        self.budget: dict[int, int] = {}  # study_id -> total
        super().__init__(url, **kwargs)

    def counts(self, study_id: int) -> dict[str, int]:
        trials = self.get_all_trials(study_id, deepcopy=False)
        stale = set(self._get_stale_trial_ids(study_id)) if self.heartbeat_interval else set()
        out = {s.name: 0 for s in TrialState}
        for t in trials:
            out[t.state.name] += 1
        out["LIVE"] = sum(1 for t in trials if t.state == TrialState.RUNNING and
                          t._trial_id not in stale)
        out["FINISHED"] = out["COMPLETE"] + out["PRUNED"]
        return out

    def _check_budget(self, study_id: int) -> None:
        total = self.budget.get(study_id)
        if total is None:
            return
        c = self.counts(study_id)
        if c["FINISHED"] + c["LIVE"] >= total:
            raise BudgetReached(f"{c['FINISHED']} finished + {c['LIVE']} running = "
                                f"{c['FINISHED'] + c['LIVE']} of {total} trials")

    def _create_new_trial(self, study_id: int, template_trial: FrozenTrial | None = None
                          ) -> FrozenTrial:
        if template_trial is not None:  # enqueue_trial / copies: not a new budgeted trial
            return super()._create_new_trial(study_id, template_trial)
        with self.lock():
            self._check_budget(study_id)
            return super()._create_new_trial(study_id, template_trial)


def open_storage(url: str, heartbeat_s: int | None = 60) -> BudgetStorage:
    """Open (creating tables as needed) the Optuna storage at ``url``; a sqlite file gets a
    generous lock timeout and its folder. Raises :class:`TuneError` with the fix."""
    db = tr.sqlite_path(url)
    engine_kwargs: dict[str, Any] = {}
    if db is not None:
        try:
            db.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise TuneError(f"storage {url}: cannot create {db.parent} ({exc})") from None
        engine_kwargs = {"connect_args": {"timeout": 120}}
    elif url.startswith("sqlite"):
        raise TuneError(f"storage {url!r}: a sqlite URL is sqlite:///<absolute or relative "
                        "path to the .db file>")
    lock = _Lock(db)
    try:
        with lock(), warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return BudgetStorage(url, lock=lock, engine_kwargs=engine_kwargs,
                                 heartbeat_interval=heartbeat_s)
    except Exception as exc:  # sqlalchemy: ArgumentError, OperationalError, ImportError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TuneError(f"cannot open the Optuna storage {safe_url(url)} ({type(exc).__name__}: "
                        f"{first}); give a database URL such as sqlite:///optuna/optuna.db or "
                        "postgresql://user@host/db (storage: in the tune file or --storage)"
                        ) from None


# --- the Lightning side -------------------------------------------------------------------------


def _pruning_callback_cls() -> type:
    from lightning.pytorch.callbacks import Callback

    class PruningCallback(Callback):
        """Report ``monitor`` (times ``sign``) to the trial after every validation epoch and
        raise :class:`optuna.TrialPruned` when the study's pruner says so."""

        def __init__(self, trial: optuna.Trial, monitor: str, sign: float = 1.0) -> None:
            self.trial, self.monitor, self.sign = trial, monitor, sign
            self.epochs = 0

        def on_train_epoch_end(self, trainer: Any, pl_module: Any) -> None:
            self.epochs = trainer.current_epoch + 1

        def on_validation_end(self, trainer: Any, pl_module: Any) -> None:
            if trainer.sanity_checking:
                return
            value = trainer.callback_metrics.get(self.monitor)
            if value is None:
                raise TuneError(f"pruning metric {self.monitor!r} was not logged; logged: "
                                f"{', '.join(sorted(trainer.callback_metrics)) or 'none'} "
                                "(no validation episodes in the dataset?)")
            epoch = int(trainer.current_epoch)
            self.trial.report(self.sign * float(value), step=epoch)
            if self.trial.should_prune():
                self.epochs = epoch + 1
                raise optuna.TrialPruned(f"pruned at epoch {epoch} "
                                         f"({self.monitor}={float(value):.5g})")

    return PruningCallback


def PruningCallback(trial: optuna.Trial, monitor: str, sign: float = 1.0) -> Any:  # noqa: N802
    """A Lightning callback (class built lazily: importing this module stays cheap)."""
    return _pruning_callback_cls()(trial, monitor, sign)


def rollout_objective(cfg: Any, ckpt: Path, metric: str, out_dir: Path) -> dict[str, float]:
    """The composed ``eval.*`` protocol on ``ckpt``; returns the success metrics plus
    ``success/rate`` (mean over motions)."""
    policy, image_size = policy_from_config(cfg, ckpt)
    result = evaluate_from_config(cfg, policy, image_size, out_dir, videos=0)
    metrics = tr.success_metrics(result.counts())
    rates = [metrics[tr.success_metric(m, "rate")] for m in cfg.eval.motions]
    metrics[SUCCESS_RATE] = float(sum(rates) / len(rates))
    return metrics


# --- one study --------------------------------------------------------------------------------


class Tuner:
    """One ``dava-tune`` process on one study: storage, study, parent run, objective."""

    def __init__(self, spec: TuneSpec, extra_overrides: Sequence[str] = (),
                 storage: str | None = None, n_trials: int | None = None) -> None:
        self.spec = spec
        if n_trials is not None:
            spec.n_trials = n_trials
            check_spec(spec, "--n-trials")
        self.extra = list(extra_overrides)
        self.root = tr.repo_root()
        self.url = storage or spec.storage or default_storage(spec.study, self.root)
        self.out_root = self.root / "outputs" / "tune" / spec.study
        self.base = preflight(spec, self.extra, self.out_root / "preflight")
        self.reports_dir = Path(self.base.paths.reports_dir) / spec.study
        self.storage = open_storage(self.url, spec.heartbeat_s)
        self.client = tr.connect(self.base.tracking.uri,
                                 timeout_s=float(self.base.tracking.check_timeout_s))
        self.experiment_id = tr.get_or_create_experiment(self.client, spec.experiment)
        self.study, self.worker = self._open_study()
        self.parent_id = self._parent_run()
        self.failures = 0
        self.stopped_for_failures = False

    # -- set-up
    def _open_study(self) -> tuple[optuna.Study, int]:
        spec = self.spec
        with self.storage.lock():
            try:
                study = optuna.create_study(
                    study_name=spec.study, storage=self.storage,
                    direction=optuna.study.StudyDirection[spec.direction.upper()],
                    pruner=make_pruner(spec.pruner), load_if_exists=True,
                    sampler=optuna.samplers.RandomSampler())  # replaced below
            except Exception as exc:
                raise TuneError(f"cannot open study {spec.study!r} in "
                                f"{safe_url(self.url)}: {exc}") from None
            attrs = study.user_attrs
            ident = spec.identity()
            if ATTR_SPEC not in attrs:
                study.set_user_attr(ATTR_SPEC, ident)
            elif attrs[ATTR_SPEC] != ident:
                raise TuneError(
                    f"study {spec.study!r} in {safe_url(self.url)} was created with a different "
                    f"search space or objective ({_diff(attrs[ATTR_SPEC], ident)}); give the "
                    "tune file a new study name (study: ...), or restore the old settings")
            if study.direction.name.lower() != spec.direction:
                raise TuneError(f"study {spec.study!r} is {study.direction.name.lower()}d; "
                                f"the tune file says {spec.direction}")
            worker = int(attrs.get(ATTR_WORKERS, 0))
            study.set_user_attr(ATTR_WORKERS, worker + 1)
        study.sampler = make_sampler(spec.sampler, worker)
        self.storage.budget[study._study_id] = spec.n_trials
        return study, worker

    def _parent_run(self) -> str:
        key = f"{ATTR_PARENT}.{hashlib.sha256(self.client.tracking_uri.encode()).hexdigest()[:8]}"
        with self.storage.lock():
            run_id = self.study.user_attrs.get(key)
            if run_id:
                try:
                    run = self.client.get_run(run_id)
                    if run.info.lifecycle_stage != "deleted":
                        if run.info.status != "RUNNING":
                            self.client.update_run(run_id, status="RUNNING")
                        return str(run_id)
                except tr.MlflowException:
                    pass
            commit, dirty = tr.git_state()
            run = self.client.create_run(self.experiment_id, run_name=f"tune-{self.spec.study}",
                                         tags={TAG_STUDY: self.spec.study,
                                               TAG_TUNE_FILE: str(self.spec.path),
                                               "optuna.storage": safe_url(self.url),
                                               tr.TAG_GIT_COMMIT: commit,
                                               tr.TAG_GIT_DIRTY: str(dirty).lower()})
            run_id = run.info.run_id
            s = self.spec
            tr.log_params(self.client, run_id, {
                "study": s.study, "direction": s.direction, "objective": s.objective,
                "prune_metric": s.pruning_metric, "sampler": s.sampler, "pruner": s.pruner,
                "overrides": s.overrides, "space": {p.key: p.to_dict() for p in s.params}})
            self.study.set_user_attr(key, run_id)
        return str(run_id)

    # -- the objective
    def trial_overrides(self, trial: optuna.Trial) -> list[str]:
        return [p.override(p.suggest(trial)) for p in self.spec.params]

    def objective(self, trial: optuna.Trial) -> float:
        spec = self.spec
        out = self.out_root / f"trial-{trial.number:04d}"
        tuned = self.trial_overrides(trial)
        cfg = compose(merge_overrides(spec.overrides, self.extra, tuned), out)
        dc.validate(cfg)
        if cfg.torch_threads:
            import torch

            torch.set_num_threads(int(cfg.torch_threads))
        run = self.client.create_run(self.experiment_id, run_name=f"trial-{trial.number:03d}",
                                     tags={TAG_PARENT: self.parent_id, TAG_STUDY: spec.study,
                                           TAG_TRIAL: str(trial.number), TAG_STATE: "RUNNING",
                                           tr.TAG_MODEL: str(cfg.model.name),
                                           tr.TAG_SEED: str(cfg.seed),
                                           tr.TAG_PRESET: str(cfg.preset),
                                           tr.TAG_CONFIG_HASH: tr.config_hash(cfg),
                                           "optuna.params": json.dumps(trial.params)})
        run_id = run.info.run_id
        trial.set_user_attr(ATTR_RUN, run_id)
        trial.set_user_attr(ATTR_WORKER, self.worker)
        tr.log_params(self.client, run_id, cfg)
        cb = PruningCallback(trial, spec.pruning_metric, spec.prune_sign)
        t0 = time.perf_counter()
        try:
            _, trainer = fit_from_config(cfg, out, callbacks=[cb],
                                         logger=tr.client_logger(self.client, run_id))
            trial.set_user_attr(ATTR_EPOCHS, cb.epochs)
            metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
            if spec.rollout_objective:
                ckpt = out / "final.ckpt"  # the weights after the last epoch
                trainer.save_checkpoint(ckpt)
                success = rollout_objective(cfg, ckpt, spec.objective, out / "eval")
                tr.log_metrics(self.client, run_id, success, step=cb.epochs)
                metrics.update(success)
            if spec.objective not in metrics:
                raise TuneError(f"objective {spec.objective!r} was not logged; logged: "
                                f"{', '.join(sorted(metrics))}")
            value = metrics[spec.objective]
            tr.log_metrics(self.client, run_id, {"objective": value,
                                                 "time/fit_s": time.perf_counter() - t0},
                           step=cb.epochs)
            if not math.isfinite(value):
                raise FloatingPointError(f"objective {spec.objective} = {value}")
        except optuna.TrialPruned:
            trial.set_user_attr(ATTR_EPOCHS, cb.epochs)
            tr.log_metrics(self.client, run_id, {"pruned_at_epoch": cb.epochs - 1,
                                                 "time/fit_s": time.perf_counter() - t0})
            self.client.set_tag(run_id, TAG_STATE, TrialState.PRUNED.name)
            self.client.set_terminated(run_id, status="KILLED")
            raise
        except Exception as exc:
            self.client.set_tag(run_id, TAG_STATE, TrialState.FAIL.name)
            tr.fail_run(self.client, run_id, exc)
            raise
        except BaseException:  # Ctrl-C, SIGTERM (Lightning turns Ctrl-C into SystemExit)
            trial.set_user_attr(TAG_INTERRUPTED, True)
            tr.set_tags(self.client, run_id, {TAG_STATE: TrialState.FAIL.name,
                                              TAG_INTERRUPTED: "true"})
            self.client.set_terminated(run_id, status="KILLED")
            raise KeyboardInterrupt from None  # Optuna marks the trial FAIL and re-raises it
        self.client.set_tag(run_id, TAG_STATE, TrialState.COMPLETE.name)
        tr.finish_run(self.client, run_id)
        return value

    # -- after each trial
    def after_trial(self, study: optuna.Study, trial: FrozenTrial) -> None:
        if trial.state == TrialState.FAIL:
            self.failures += 1
            if self.failures >= self.spec.max_consecutive_failures:
                print(f"{PROG}: stopping after {self.failures} failed trials in a row; see the "
                      "errors above (and tag dava.error of the trial runs)", file=sys.stderr)
                self.stopped_for_failures = True
                study.stop()
        else:
            self.failures = 0
        self.update_parent()

    def counts(self) -> dict[str, int]:
        return self.storage.counts(self.study._study_id)

    def update_parent(self, final: bool = False) -> None:
        c = self.counts()
        tr.log_metrics(self.client, self.parent_id, {
            "trials/complete": c["COMPLETE"], "trials/pruned": c["PRUNED"],
            "trials/fail": c["FAIL"]}, step=c["FINISHED"])
        best = best_trial(self.study)
        if best is not None:
            value = float(best.value)  # type: ignore[arg-type]  # COMPLETE: has a value
            tr.log_metrics(self.client, self.parent_id, {"best_value": value},
                           step=c["FINISHED"])
            tr.set_tags(self.client, self.parent_id, {
                "best_trial": str(best.number), "best_value": repr(value),
                **{f"best.{k}": str(v) for k, v in best.params.items()}})
            self.client.log_text(self.parent_id, json.dumps(
                {"trial": best.number, "value": best.value, "params": best.params,
                 "overrides": [p.override(best.params[p.key]) for p in self.spec.params
                               if p.key in best.params]}, indent=2), "best_params.json")
        if final and c["FINISHED"] >= self.spec.n_trials and c["LIVE"] == 0:
            self.client.set_terminated(self.parent_id, status="FINISHED")

    # -- the loop
    def optimize(self, trials_this_run: int | None = None, timeout: float | None = None
                 ) -> dict[str, int]:
        from optuna.study import MaxTrialsCallback

        c = self.counts()
        if c["FINISHED"] + c["LIVE"] >= self.spec.n_trials:
            running = f" and {c['LIVE']} running elsewhere" if c["LIVE"] else ""
            print(f"{PROG}: study {self.spec.study!r} has {c['FINISHED']} finished trials"
                  f"{running} of {self.spec.n_trials}: nothing to run", file=sys.stderr)
        else:
            print(f"{PROG}: study {self.spec.study!r} ({safe_url(self.url)}): {c['FINISHED']} "
                  f"of {self.spec.n_trials} trials finished, worker {self.worker}",
                  file=sys.stderr)
            try:
                self.study.optimize(
                    self.objective, n_trials=trials_this_run, timeout=timeout,
                    catch=(Exception,), gc_after_trial=True,
                    callbacks=[MaxTrialsCallback(self.spec.n_trials, states=FINISHED),
                               self.after_trial])
            except BudgetReached as exc:
                print(f"{PROG}: budget reached ({exc})", file=sys.stderr)
        self.update_parent(final=True)
        return self.counts()

    def interrupted(self) -> None:
        """Ctrl-C / SIGTERM: the parent run is KILLED unless other processes are working."""
        with contextlib.suppress(Exception):
            if self.counts()["LIVE"] == 0:
                self.client.set_terminated(self.parent_id, status="KILLED")


def _diff(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if a == b:
            continue
        if k == "params" and isinstance(a, list) and isinstance(b, list):
            pa = {p.get("key"): p for p in a if isinstance(p, Mapping)}
            pb = {p.get("key"): p for p in b if isinstance(p, Mapping)}
            out += [f"params.{key}: stored {pa.get(key)}, now {pb.get(key)}"
                    for key in sorted(set(pa) | set(pb), key=str) if pa.get(key) != pb.get(key)]
        else:
            out.append(f"{k}: stored {a!r}, now {b!r}")
    return "; ".join(out)


def best_trial(study: optuna.Study) -> FrozenTrial | None:
    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if t.value is not None and math.isfinite(t.value)]
    if not done:
        return None
    pick = min if study.direction == optuna.study.StudyDirection.MINIMIZE else max
    return pick(done, key=lambda t: (t.value, -t.number) if pick is max else
                (t.value, t.number))


# --- reports ------------------------------------------------------------------------------------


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
        lines.append(f"- storage: `{safe_url(storage_url)}`")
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


# --- entry point --------------------------------------------------------------------------------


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
        base = compose(merge_overrides(spec.overrides, args.overrides),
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
