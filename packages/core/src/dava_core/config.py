"""Typed configuration: the dataclasses behind the Hydra tree in ``dava_core/conf`` and the
start-up checks that reject a bad config with one clear message before any training.

Importing this module registers the schema (``dava_schema``) in Hydra's ConfigStore and the
resolvers the YAML uses (``dava_home``, ``dava_threads_per_job``); ``conf/config.yaml`` lists
the schema first in its defaults, so every composed config is type-checked by OmegaConf.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from dava_core.tracking import repo_root

CONF_MODULE = "dava_core.conf"
CONF_DIR = Path(__file__).resolve().parent / "conf"
SWEEPS_DIR_NAME = "sweeps"

# name -> (query, predictor); None for the two existing models (not of the family).
MODELS: dict[str, tuple[str | None, str | None]] = {
    "active_layered": ("active", "layered"),
    "active_single": ("active", "single"),
    "passive_layered": ("passive", "layered"),
    "passive_single": ("passive", "single"),
    "vanilla_fcn": (None, None),
    "fcn_attention": (None, None),
}
# Column order of the paper's Table I.
TABLE_MODELS: tuple[str, ...] = ("active_layered", "vanilla_fcn", "fcn_attention",
                                 "active_single", "passive_layered", "passive_single")
PRESETS: tuple[str, ...] = ("smoke", "quick", "paper")


class ConfigError(ValueError):
    """A config that must not reach training; the message names the key and the fix."""


@dataclass
class DataConfig:
    """The demonstration dataset and how batches are drawn from it."""

    name: str = "tooluse"
    path: str = MISSING  # data/<name>.h5 under paths.data_dir
    image_height: int = 64
    image_width: int = 64
    batch_size: int = 5
    num_workers: int = 0
    max_train_episodes: int | None = None  # None: all


@dataclass
class ModelConfig:
    """Hyperparameters of one model (DESIGN, "The models"). ``query``/``predictor`` are set for
    the Active/Passive x Layered/Single family and None for the two existing models."""

    name: str = MISSING
    query: str | None = None  # active | passive
    predictor: str | None = None  # layered | single
    conv_filters: list[int] = field(default_factory=lambda: [30, 30])  # then q_dim * heads
    kernel_size: int = 3
    stride: int = 2
    q_dim: int = 10
    v_dim: int = 10
    heads: int = 4
    query_units: list[int] = field(default_factory=lambda: [300, 100, 60])
    shared_units: int = 20
    modal_units: int = 30
    rnn_units: int = 50  # the existing models' single recurrent layer
    alpha_feat: float = 0.001
    alpha_coord: float = 0.0001
    alpha_joint: float = 0.9
    alpha_image: float = 0.1  # the existing models' image prediction loss


@dataclass
class TrainerConfig:
    """Optimisation and the Lightning Trainer."""

    max_epochs: int = 15000
    lr: float = 0.001
    optimizer: str = "adam"
    gradient_clip_val: float | None = None
    accelerator: str = "auto"
    devices: int = 1
    precision: str = "32-true"
    deterministic: bool = True
    val_every_n_epochs: int = 10
    checkpoint_every_n_epochs: int = 50
    log_every_n_epochs: int = 1


@dataclass
class EvalConfig:
    """Closed-loop rollouts (DESIGN, "Evaluation protocol")."""

    motions: list[str] = field(default_factory=lambda: ["picking", "dragging", "consecutive"])
    trials_per_motion: int = 30
    layouts: str | None = None  # a layout-set file; None: the simulator's seeded test layouts
    seed: int = 1000
    horizon_margin: float = 1.2  # rollout steps = margin x demonstration length
    record_videos: int = 2  # videos per motion, with attention overlays
    checkpoint: str = "last"  # the primary number is the last checkpoint, never the best


@dataclass
class TrackingConfig:
    """MLflow: store, experiment and the rerun policy."""

    uri: str | None = None  # None: $MLFLOW_TRACKING_URI, else sqlite under the repo
    experiment: str = "dava"
    check_timeout_s: float = 3.0
    skip_finished: bool = True
    resume: bool = True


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
    model: ModelConfig = field(default_factory=ModelConfig)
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


register()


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
    if m.name not in MODELS:
        raise ConfigError(f"unknown model {m.name!r}; valid models: {', '.join(MODELS)}")
    query, predictor = MODELS[m.name]
    if (m.query, m.predictor) != (query, predictor):
        raise ConfigError(f"model {m.name!r} needs query={query} predictor={predictor}, got "
                          f"query={m.query} predictor={m.predictor}; use model={m.name} "
                          "without overriding them")
    if cfg.preset not in PRESETS:
        raise ConfigError(f"unknown preset {cfg.preset!r}; valid presets: {', '.join(PRESETS)}")
    t = cfg.trainer
    if t.max_epochs is None or t.max_epochs < 1:
        raise ConfigError(f"trainer.max_epochs must be a positive number of epochs, "
                          f"got {t.max_epochs}")
    _positive(t.lr, "trainer.lr")
    _positive(cfg.data.batch_size, "data.batch_size")
    for key in ("q_dim", "v_dim", "heads", "shared_units", "modal_units", "rnn_units"):
        _positive(getattr(m, key), f"model.{key}")
    for key in ("alpha_feat", "alpha_coord", "alpha_joint", "alpha_image"):
        _positive(getattr(m, key), f"model.{key}", allow_zero=True)
    unknown = sorted(set(cfg.eval.motions) - {"picking", "dragging", "consecutive"})
    if unknown:
        raise ConfigError(f"eval.motions has unknown motion(s) {unknown}; "
                          "valid: picking, dragging, consecutive")
    _positive(cfg.eval.trials_per_motion, "eval.trials_per_motion")
    if cfg.torch_threads is not None:
        _positive(cfg.torch_threads, "torch_threads")
    if check_dataset:
        check_dataset_matches(cfg)


def check_dataset_matches(cfg: Any) -> dict[str, Any]:
    """The dataset's root attributes, after checking the file exists and holds images of the
    configured size."""
    from dava_sim.dataset import DatasetError, read_attrs

    path = Path(cfg.data.path)
    if not path.is_file():
        raise ConfigError(f"dataset file {path} does not exist (data.path); create it with "
                          f"`dava-collect` or point data.path at an existing file")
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
