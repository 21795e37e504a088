"""The tune file: search space, budget, sampler and pruner (``sweeps/tune_<name>.yaml``)."""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from dava_core.experiments import config as dc
from dava_core.experiments import tracking as tr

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
