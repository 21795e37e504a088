"""Typed configuration: the dataclasses behind the Hydra tree in ``dava_core/conf`` and the
start-up checks that reject a bad config with one clear message before any training.

Importing this module registers the schema (``dava_schema``) in Hydra's ConfigStore and the
resolvers the YAML uses (``dava_home``, ``dava_threads_per_job``); ``conf/config.yaml`` lists
the schema first in its defaults, so every composed config is type-checked by OmegaConf.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from dava_core.data.config import DataConfig, plain_dict
from dava_core.experiments.tracking import (  # noqa: F401  (MEAN_PLAN: dc.MEAN_PLAN, as EXPERT)
    EXPERT,
    MEAN_PLAN,
    REFERENCES,
    repo_root,
)
from dava_core.training.config import TrainerConfig

CONF_MODULE = "dava_core.conf"
CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
SWEEPS_DIR_NAME = "sweeps"



def table_models() -> tuple[str, ...]:
    """The models of Table I in column order: the registry's list
    (:func:`dava_core.models.registry.table_models`)."""
    from dava_core.models.registry import table_models as registered

    return registered()


def sweep_models() -> tuple[str, ...]:
    """The cells of the Table I sweep: the table's models, then the two reference columns."""
    return (*table_models(), *REFERENCES)


def known_models() -> tuple[str, ...]:
    """Every name ``model=`` takes: the registered models and the two references."""
    from dava_core.models.registry import available_models

    return (*available_models(), *REFERENCES)


def family_variant(name: str) -> tuple[str | None, str | None]:
    """``(query, predictor)`` of a model of the Active/Passive x Layered/Single family;
    ``(None, None)`` for every other model and the references."""
    from dava_core.models.model import VARIANTS

    v = VARIANTS.get(name)
    return (v.query, v.predictor) if v is not None else (None, None)


PRESETS: tuple[str, ...] = ("smoke", "quick", "quick32", "quick32_target", "quick32_target_e200",
                            "quick32_target_e400", "cpu", "paper")


class ConfigError(ValueError):
    """A config that must not reach training; the message names the key and the fix."""


@dataclass
class EvalConfig:
    """Closed-loop rollouts (DESIGN, "Evaluation protocol")."""

    motions: list[str] = field(default_factory=lambda: ["picking", "dragging", "consecutive"])
    trials_per_motion: int = 30
    layouts: str | None = None  # a layout-set file; None: the seeded layouts of layout_set
    # test: the committed tables only; selection: where levers, recipes and checkpoints are
    # chosen (dava_core.evaluation.layout_sets, seeded by the dataset's validation seeds)
    layout_set: str = "test"
    seed: int = 1000  # the test set's seed
    horizon_margin: float = 1.2  # rollout steps = margin x demonstration length
    record_videos: int = 2  # videos per motion, with attention overlays
    batch_size: int = 30  # trials advanced together (one batched policy.step per control step)
    checkpoint: str = "last"  # the primary number is the last checkpoint, never the best
    # closed-loop input filter: the model sees a x measured joints + (1 - a) x its previous
    # command (dava_core.evaluation.policy); 1 = the measured joints, as in teacher forcing
    joint_feedback: float = 1.0
    # measured: the model sees the measured joints; held: the first step's joints at every step,
    # as in the training sequences joint dropout holds (dava_core.evaluation.policy)
    joint_input: str = "measured"
    # the success curve during training (dava_core.evaluation.success_curve): every K epochs, this
    # many trials per motion at validation layouts; 0 = off
    curve_every_n_epochs: int = 0
    curve_trials_per_motion: int = 10
    # log attention/* (dava_core.analysis.attention_targets) every K epochs, 0 = off
    attention_probe_every_n_epochs: int = 0


@dataclass
class TrackingConfig:
    """MLflow: store, experiment and the rerun policy."""

    uri: str | None = None  # None: $MLFLOW_TRACKING_URI, else sqlite under the repo
    experiment: str = "dava"
    check_timeout_s: float = 3.0
    skip_finished: bool = True
    resume: bool = True
    # the lever a run measures (tag dava.lever), for the lever table (dava-report --levers);
    # a label, not part of the cell's identity
    lever: str | None = None


@dataclass
class PathsConfig:
    """Absolute folders; nothing depends on the working directory."""

    root: str = MISSING
    data_dir: str = MISSING
    output_dir: str = MISSING  # ${hydra:runtime.output_dir}
    reports_dir: str = MISSING


@dataclass
class DavaConfig:
    """The whole resolved configuration of one ``dava-train`` job."""

    data: DataConfig = field(default_factory=DataConfig)
    # the model's own keys: typed by its node in group model_schema (model_schema()), which
    # conf/config.yaml puts under the model's yaml
    model: Any = field(default_factory=lambda: {"name": MISSING})
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    paths: PathsConfig = field(default_factory=PathsConfig)
    seed: int = 0
    preset: str = MISSING
    sweep_name: str | None = None
    torch_threads: int | None = None  # None: torch's default


def threads_per_job(n_jobs: Any, cpus: int | None = None) -> int:
    """Torch threads for one of ``n_jobs`` parallel jobs (joblib's -1 means one job per CPU)."""
    cpus = cpus or os.cpu_count() or 1
    n = int(n_jobs)
    if n <= 0:
        n = cpus
    return max(1, cpus // n)


def register() -> None:
    """Register the schema and resolvers (idempotent; done on import)."""
    ConfigStore.instance().store(name="dava_schema", node=DavaConfig)
    OmegaConf.register_new_resolver("dava_home", lambda: str(repo_root()), replace=True)
    OmegaConf.register_new_resolver("dava_threads_per_job", threads_per_job, replace=True)
    # the Table I sweep's cells from the registry (sweeps/table1.yaml: ${dava_sweep_models:})
    OmegaConf.register_new_resolver("dava_sweep_models", lambda: ",".join(sweep_models()),
                                    replace=True)


MODEL_SCHEMA_GROUP = "model_schema"


def model_schema(name: str) -> type:
    """The typed keys of model ``name`` as one dataclass for Hydra: ``name`` and every field of
    its network and loss config classes (:func:`dava_core.models.registry.config_classes`) at
    the model's defaults. Stored as ``model_schema/<name>`` and put under ``model`` before the
    model's yaml (conf/config.yaml), so OmegaConf type-checks ``model.*`` and an override of a
    key the model does not have is an error naming it. Choices that OmegaConf cannot type
    (``Literal``) are typed ``str`` here and checked by the model's own config class."""
    from dava_core.models.registry import config_classes as registered
    from dava_core.models.registry import model_defaults

    fields_: list[tuple[str, Any, Any]] = [("name", str, dataclasses.field(default=name))]
    try:
        classes = () if name in REFERENCES else registered(name)
    except ValueError:  # a model that declares no config classes takes no keys
        classes = ()
    if classes:
        defaults = model_defaults(name)
        seen = {"name"}
        for cls in classes:
            hints = typing.get_type_hints(cls)
            for f in dataclasses.fields(cls):
                if f.name in seen:
                    continue
                seen.add(f.name)
                value = defaults[f.name]
                if isinstance(value, (list, tuple)):
                    default = dataclasses.field(default_factory=lambda v=value: list(v))
                else:
                    default = dataclasses.field(default=value)
                fields_.append((f.name, _omegaconf_type(hints[f.name]), default))
    cls_name = "".join(p.capitalize() for p in name.split("_")) + "Keys"
    return dataclasses.make_dataclass(cls_name, fields_)


def _omegaconf_type(hint: Any) -> Any:
    """``hint`` as OmegaConf types it: ``Literal`` -> ``str``, ``tuple[int, ...]`` ->
    ``list[int]``, ``X | None`` -> ``Optional[X]``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Literal:
        return str
    if origin is tuple:
        return list[args[0]] if args else list  # type: ignore[valid-type]
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        # typing.Optional, not X | None: OmegaConf reads the typing form
        return typing.Optional[_omegaconf_type(rest[0])] if len(rest) == 1 else Any  # noqa: UP045
    return hint


def register_model_configs() -> None:
    """The model group's nodes for every registered model and the references:
    ``model_schema/<name>`` (:func:`model_schema`, the typed keys), and ``model/<name>`` =
    ``{name: <name>}`` where the model has no ``conf/model/<name>.yaml``. So a model
    registered by a package of its own (``register_model``, or an entry point in group
    ``dava.models``) trains with ``dava-train model=<name> model.<key>=...`` without a file here.
    Called before composing (the Hydra app, the tuner)."""
    from dava_core.models.registry import available_models

    store = ConfigStore.instance()
    for name in (*available_models(), *REFERENCES):
        store.store(group=MODEL_SCHEMA_GROUP, name=name, node=model_schema(name))
        if not (CONF_DIR / "model" / f"{name}.yaml").is_file():
            store.store(group="model", name=name, node={"name": name})


register()
register_model_configs()


def sweeps_dir() -> Path:
    """The checkout's ``sweeps/`` folder (code, so ``$DAVA_HOME`` does not move it)."""
    return repo_root(honour_env=False) / SWEEPS_DIR_NAME


# --- start-up checks ------------------------------------------------------------------------


def _positive(value: Any, key: str, allow_zero: bool = False) -> None:
    if value is None or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{key} must be {bound}, got {value}")


def validate(cfg: Any, check_dataset: bool = True) -> None:
    """Raise :class:`ConfigError` with one clear message for the first problem found: an
    unknown or inconsistent model, a non-positive epoch count or rate, and (``check_dataset``)
    a missing dataset file or an image size that does not match the dataset's."""
    m = cfg.model
    known = known_models()
    if m.name not in known:
        raise ConfigError(f"unknown model {m.name!r}; valid models: {', '.join(known)}")
    query, predictor = family_variant(m.name)
    if (m.get("query"), m.get("predictor")) != (query, predictor):
        raise ConfigError(f"model {m.name!r} needs query={query} predictor={predictor}, got "
                          f"query={m.get('query')} predictor={m.get('predictor')}; use "
                          f"model={m.name} without overriding them")
    if cfg.preset not in PRESETS:
        raise ConfigError(f"unknown preset {cfg.preset!r}; valid presets: {', '.join(PRESETS)}")
    # each section's own checks (training.config, data.config), their messages named as the
    # Hydra keys
    for section, cls in (("trainer", TrainerConfig), ("data", DataConfig)):
        try:
            cls.coerce(cfg[section])
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{section}.{exc}") from None
    from dava_core.data.windows import check_tbptt

    try:  # the data module's check across the two sections
        check_tbptt(cfg.trainer.tbptt_steps, bool(cfg.data.bucket_by_length),
                    "trainer.tbptt_steps", "data.bucket_by_length")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    module_kwargs(m)  # every key set applies to this model and its config accepts the values
    unknown = sorted(set(cfg.eval.motions) - {"picking", "dragging", "consecutive"})
    if unknown:
        raise ConfigError(f"eval.motions has unknown motion(s) {unknown}; "
                          "valid: picking, dragging, consecutive")
    _positive(cfg.eval.trials_per_motion, "eval.trials_per_motion")
    _positive(cfg.eval.batch_size, "eval.batch_size")
    _positive(cfg.eval.record_videos, "eval.record_videos", allow_zero=True)
    _positive(cfg.eval.horizon_margin, "eval.horizon_margin")
    _positive(cfg.eval.curve_every_n_epochs, "eval.curve_every_n_epochs", allow_zero=True)
    _positive(cfg.eval.curve_trials_per_motion, "eval.curve_trials_per_motion")
    _positive(cfg.eval.attention_probe_every_n_epochs, "eval.attention_probe_every_n_epochs",
              allow_zero=True)
    from dava_core.evaluation.policy import closed_loop_input_problem

    problem = closed_loop_input_problem(cfg.eval.joint_feedback, cfg.eval.joint_input,
                                        feedback_key="eval.joint_feedback",
                                        input_key="eval.joint_input")
    if problem:
        raise ConfigError(problem)
    if cfg.eval.checkpoint != "last":
        raise ConfigError(f"eval.checkpoint={cfg.eval.checkpoint!r}: only 'last' is evaluated "
                          "(DESIGN: the primary number is the last checkpoint, never the best)")
    from dava_core.evaluation.layout_sets import LAYOUT_SETS

    if cfg.eval.layout_set not in LAYOUT_SETS:
        raise ConfigError(f"eval.layout_set={cfg.eval.layout_set!r}: valid: "
                          f"{', '.join(LAYOUT_SETS)} (selection: choose levers there; test: the "
                          "committed tables)")
    if cfg.eval.layouts is not None and cfg.eval.layout_set != "test":
        raise ConfigError(f"eval.layouts={cfg.eval.layouts} and eval.layout_set="
                          f"{cfg.eval.layout_set}: a layout file replaces the seeded sets; give "
                          "one of them")
    if cfg.eval.layouts is not None and not Path(cfg.eval.layouts).is_file():
        raise ConfigError(f"eval.layouts file {cfg.eval.layouts} does not exist; give a layout "
                          "set (.yaml/.json) or null for the seeded test layouts")
    if cfg.torch_threads is not None:
        _positive(cfg.torch_threads, "torch_threads")
    if check_dataset and m.name != EXPERT:  # the expert plans from the simulator state
        check_dataset_matches(cfg)
    elif check_dataset and cfg.eval.layout_set == "selection" and not Path(
            cfg.data.path).is_file():
        raise ConfigError(f"eval.layout_set=selection is seeded by the dataset's collection "
                          f"seed, and dataset file {cfg.data.path} (data.path) does not exist; "
                          "create it with `make collect` or point data.path at it")


def config_classes(name: str) -> tuple[type, type] | None:
    """The (network, loss) config dataclasses behind model ``name``'s keys
    (:func:`dava_core.models.registry.config_classes`); None for the reference cells."""
    if name in REFERENCES:
        return None
    from dava_core.models.registry import config_classes as registered

    try:
        return registered(name)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def module_kwargs(m: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """``cfg.model`` -> the ``(model, loss)`` dicts for :func:`build_module`
    (:func:`dava_core.models.registry.split_model_keys`: the keys set, not null, each checked
    by the config class that has it). Raises :class:`ConfigError`."""
    name = str(m.name)
    container = plain_dict(m)
    if name in REFERENCES:
        given = sorted(k for k, v in container.items() if k != "name" and v is not None)
        if given:
            raise ConfigError(f"model {name!r} takes no model.* keys, got {', '.join(given)}")
        return {}, {}
    from dava_core.models.registry import split_model_keys

    try:
        return split_model_keys(name, container)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def resolve_runtime(cfg: Any) -> None:
    """Settle what depends on the machine in ``cfg`` itself, before its hash names the cell:
    ``trainer.precision=auto`` becomes ``bf16-mixed`` where bf16 is native, else ``32-true``
    (:mod:`dava_core.training.precision`), so that a run says what it computed in."""
    from dava_core.training.precision import resolve_precision

    cfg.trainer.precision = resolve_precision(str(cfg.trainer.precision),
                                              str(cfg.trainer.accelerator))


def check_dataset_matches(cfg: Any) -> dict[str, Any]:
    """The dataset's root attributes, after checking the file exists and holds images of the
    configured size."""
    from dava_sim.dataset import DatasetError, read_attrs

    path = Path(cfg.data.path)
    if not path.is_file():
        raise ConfigError(f"dataset file {path} does not exist (data.path); create it with "
                          f"`make collect` (data/quick.h5, the quick and cpu presets' dataset) or "
                          f"`dava-collect --out {path}`, or point data.path at an existing file")
    try:
        attrs = read_attrs(path)
    except DatasetError as exc:
        raise ConfigError(str(exc)) from exc
    want = (int(cfg.data.image_height), int(cfg.data.image_width))
    have = (int(attrs["image_height"]), int(attrs["image_width"]))
    if want != have:
        raise ConfigError(
            f"data.image_height x data.image_width is {want[0]}x{want[1]} but dataset {path} "
            f"holds {have[0]}x{have[1]} images; set data.image_height={have[0]} "
            f"data.image_width={have[1]} or re-collect the dataset at {want[0]}x{want[1]}"
        )
    return attrs


def check_or_exit(cfg: Any, check_dataset: bool = True, prog: str = "dava-train") -> None:
    """:func:`validate` for entry points: on a bad config print ``<prog>: error: <message>``
    to stderr and exit with status 2, before any training."""
    try:
        validate(cfg, check_dataset=check_dataset)
    except ConfigError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
