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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from dava_core.experiments.tracking import (  # noqa: F401  (MEAN_PLAN: dc.MEAN_PLAN, as EXPERT)
    EXPERT,
    MEAN_PLAN,
    REFERENCES,
    repo_root,
)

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


PRESETS: tuple[str, ...] = ("smoke", "quick", "cpu", "paper")


class ConfigError(ValueError):
    """A config that must not reach training; the message names the key and the fix."""


@dataclass
class AugmentSettings:
    """Training-time augmentation (:class:`dava_core.data.datamodule.AugmentConfig`); 0 = off."""

    brightness: float = 0.0  # max shift of a sequence's pixels ([0, 1] units)
    contrast: float = 0.0  # max relative contrast change
    image_noise: float = 0.0  # per-pixel Gaussian std
    joint_noise: float = 0.0  # Gaussian std on the input joints (normalised units)
    joint_dropout: float = 0.0  # P(a sequence's input joints are held at its first frame)
    joint_hold_steps: int = 0  # 0: held for the whole sequence; k: for its first 1..k steps
    image_hold: float = 0.0  # P(a sequence's images are held at its first frame, first steps)
    image_hold_steps: int = 0  # k: the images held over the first 1..k steps
    image_hold_at: str = "start"  # start: the first frame only; stages: every start from neutral
    tail_hold_steps: int = 0  # each sequence continued this many steps at its final rest
    # motions whose sequences get no tail hold (dragging: a consecutive episode picks on from
    # the state a dragging one ends in)
    tail_hold_skip: list[str] = field(default_factory=list)


@dataclass
class MotionRepeatSettings:
    """Times per epoch each training episode of a motion is taken
    (:func:`dava_core.data.datamodule.repeat_motions`)."""

    picking: int = 1
    dragging: int = 1
    consecutive: int = 1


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
    bucket_by_length: bool = False  # batches of equal-length episodes (no padding compute)
    # > 0: every model's input frame minus the mean training frame, times this gain
    # (dava_core.models.frame); 0: frames as they are, in [0, 1]
    frame_gain: float = 0.0
    # each training episode of a motion k times per epoch (quick: picking 2)
    motion_repeat: MotionRepeatSettings = field(default_factory=MotionRepeatSettings)
    augment: AugmentSettings = field(default_factory=AugmentSettings)


@dataclass
class ModelConfig:
    """Hyperparameters of one model: the union of the keys the registered modules take, under
    the modules' own field names, so ``cfg.model`` flows straight into
    :func:`dava_core.models.registry.build_module` (see :func:`module_kwargs`).

    ``null`` means "the module's default". Which keys a model takes, and which of them are
    network (``model=``) or loss (``loss=``) keys, is read from the module's own config
    dataclasses (:func:`config_classes`); a key set for a model that does not take it is an
    error. ``query``/``predictor`` are set for the Active/Passive x Layered/Single family and
    null for the two existing models and the expert.
    """

    name: str = MISSING
    query: str | None = None  # active | passive
    predictor: str | None = None  # layered | single
    # -- the attention family: dava_core.models.model.ModelConfig
    heads: int | None = None  # N (FCN Attention: keypoints)
    q_dim: int | None = None
    v_dim: int | None = None
    fcn_hidden: list[int] | None = None  # FCN filters before the last layer (q_dim x heads)
    kernel: int | None = None
    stride: int | None = None  # also Vanilla FCN
    query_hidden: list[int] | None = None  # Active query MLP, then q_dim x heads
    modal_hidden: int | None = None
    shared_hidden: int | None = None
    shared_input: str | None = None  # previous | current
    single_hidden: int | None = None
    attention_temperature: float | None = None  # softmax(K.Q / tau)
    attention_normalize: bool | None = None  # cosine logits: K and Q L2-normalised first
    query_init_std: float | None = None
    query_norm: float | None = None  # every head's query rescaled to this L2 norm
    fcn_padding: str | None = None  # zeros | replicate
    joint_residual: bool | None = None  # the readout predicts command - input joints
    value_activation: str | None = None  # FCN2's last layer: linear | tanh
    # -- every model: the next commands too, and their temporal ensemble in the closed loop
    # (dava_core.models.chunking; 1 = one command per step, as printed)
    action_chunk: int | None = None
    chunk_decay: float | None = None
    # -- the existing models: dava_baselines VanillaFCNConfig / FCNAttentionConfig
    conv_filters: list[int] | None = None
    kernel_size: int | None = None
    strides: list[int] | None = None
    feat_dim: int | None = None
    rnn_units: int | None = None
    temperature: float | None = None
    heatmap_size: float | None = None
    # -- losses: dava_core.models.loss.LossConfig, dava_baselines.loss.*LossConfig
    alpha_feat: float | None = None
    alpha_coord: float | None = None
    alpha_joint: float | None = None
    alpha_image: float | None = None
    stop_target_grad: bool | None = None
    neutral_weight: float | None = None


@dataclass
class TrainerConfig:
    """Optimisation and the Lightning Trainer."""

    max_epochs: int = 15000
    lr: float = 0.001
    lr_schedule: str = "constant"  # constant | cosine (per epoch, to lr * lr_min_ratio)
    lr_min_ratio: float = 0.01
    attention_lr_scale: float = 1.0  # x lr for keys + queries (models with attention_parameters)
    optimizer: str = "adam"
    gradient_clip_val: float | None = None
    # > 0: truncated BPTT, every training batch cut into windows of this many steps, one update
    # each, the recurrent state carried across (dava_core.data.windows); 0: whole sequences
    tbptt_steps: int = 0
    accelerator: str = "auto"
    devices: int = 1
    precision: str = "32-true"  # auto: bf16-mixed where native, else 32-true (resolved at start)
    deterministic: bool = True
    val_every_n_epochs: int = 10
    checkpoint_every_n_epochs: int = 50
    log_every_n_epochs: int = 1
    progress_bar: bool | None = None  # None: a progress bar only on an interactive terminal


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
    # the Table I sweep's cells from the registry (sweeps/table1.yaml: ${dava_sweep_models:})
    OmegaConf.register_new_resolver("dava_sweep_models", lambda: ",".join(sweep_models()),
                                    replace=True)


def register_model_configs() -> None:
    """A ``model=<name>`` option for every registered model that has no
    ``conf/model/<name>.yaml``: ``{name: <name>}``, every other key the module's default. So a
    model registered by a package of its own (``register_model``, or an entry point in group
    ``dava.models``) trains with ``dava-train model=<name>`` without a file here. Called before
    composing (the Hydra app, the tuner)."""
    from dava_core.models.registry import available_models

    store = ConfigStore.instance()
    for name in available_models():
        if not (CONF_DIR / "model" / f"{name}.yaml").is_file():
            store.store(group="model", name=name, node={"name": name})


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
    known = known_models()
    if m.name not in known:
        raise ConfigError(f"unknown model {m.name!r}; valid models: {', '.join(known)}")
    query, predictor = family_variant(m.name)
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
    if t.lr_schedule not in ("constant", "cosine"):
        raise ConfigError(f"trainer.lr_schedule={t.lr_schedule!r}: use constant or cosine")
    if not 0.0 <= t.lr_min_ratio <= 1.0:
        raise ConfigError(f"trainer.lr_min_ratio must be in [0, 1], got {t.lr_min_ratio}")
    _positive(t.attention_lr_scale, "trainer.attention_lr_scale")
    from dava_core.data.windows import check_tbptt

    try:  # the data module's own check, its message naming the Hydra keys
        check_tbptt(t.get("tbptt_steps", 0), bool(cfg.data.bucket_by_length),
                    "trainer.tbptt_steps", "data.bucket_by_length")
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    _positive(cfg.data.batch_size, "data.batch_size")
    if not float(cfg.data.get("frame_gain", 0.0)) >= 0:
        raise ConfigError(f"data.frame_gain must be >= 0 (0 = frames as they are), got "
                          f"{cfg.data.frame_gain}")
    # the data module's own checks, their messages named as the Hydra keys (data.augment.*,
    # data.motion_repeat.*)
    from dava_core.data.datamodule import AugmentConfig, repeat_motions

    try:
        AugmentConfig(**dict(cfg.data.augment))
        repeat_motions([], dict(cfg.data.motion_repeat))
    except ValueError as exc:
        raise ConfigError(f"data.{exc}") from None
    _positive(t.val_every_n_epochs, "trainer.val_every_n_epochs")
    _positive(t.checkpoint_every_n_epochs, "trainer.checkpoint_every_n_epochs")
    if t.gradient_clip_val is not None:
        _positive(t.gradient_clip_val, "trainer.gradient_clip_val")
    for key in ("heads", "q_dim", "v_dim", "kernel", "stride", "modal_hidden", "shared_hidden",
                "single_hidden", "attention_temperature", "query_norm",
                "kernel_size", "feat_dim", "rnn_units", "temperature",
                "heatmap_size"):
        if getattr(m, key) is not None:
            _positive(getattr(m, key), f"model.{key}")
    for key in ("alpha_feat", "alpha_coord", "alpha_joint", "alpha_image", "neutral_weight"):
        if getattr(m, key) is not None:
            _positive(getattr(m, key), f"model.{key}", allow_zero=True)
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
    from dava_core.training.precision import PRECISIONS

    if str(cfg.trainer.precision) not in PRECISIONS:
        raise ConfigError(f"trainer.precision={cfg.trainer.precision!r}: valid: "
                          f"{', '.join(PRECISIONS)} (auto: bf16 autocast where the hardware has "
                          "it natively, else fp32)")
    if not 0.0 <= float(cfg.eval.joint_feedback) <= 1.0:
        raise ConfigError(f"eval.joint_feedback={cfg.eval.joint_feedback}: must be in [0, 1] "
                          "(1 = the measured joints, as in training)")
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


_FAMILY_CONFIGS = ("dava_core.models.model:ModelConfig", "dava_core.models.loss:LossConfig")


def config_classes(name: str) -> tuple[type, type] | None:
    """The (network, loss) config dataclasses behind model ``name``'s ``model=`` and
    ``loss=`` dicts; None for the reference cells (no keys)."""
    if name in REFERENCES:
        return None
    if family_variant(name)[0] is not None:  # the attention family: one module
        import importlib

        out = []
        for spec in _FAMILY_CONFIGS:
            mod, _, attr = spec.partition(":")
            out.append(getattr(importlib.import_module(mod), attr))
        return out[0], out[1]
    from dava_core.models.registry import get_builder

    try:
        builder = get_builder(name)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    mcls, lcls = (getattr(builder, "model_config_cls", None),
                  getattr(builder, "loss_config_cls", None))
    if mcls is None or lcls is None:
        raise ConfigError(f"model {name!r} ({builder!r}) declares no model_config_cls / "
                          "loss_config_cls, so its model.* keys cannot be checked")
    return mcls, lcls


def module_kwargs(m: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """``cfg.model`` -> the ``(model, loss)`` dicts for :func:`build_module`: the keys set
    (not null), each sent to the config dataclass that has it, both checked by that class's
    ``from_dict`` (unknown keys, value checks). Raises :class:`ConfigError`."""
    name = str(m.name)
    container = OmegaConf.to_container(m, resolve=True) if OmegaConf.is_config(m) else dict(m)
    assert isinstance(container, dict)
    given: dict[str, Any] = {str(k): v for k, v in container.items()
                             if k != "name" and v is not None}
    classes = config_classes(name)
    if classes is None:
        if given:
            raise ConfigError(f"model {name!r} takes no model.* keys, got "
                              f"{', '.join(sorted(given))}")
        return {}, {}
    mcls, lcls = classes
    mkeys = {f.name for f in dataclasses.fields(mcls)}
    lkeys = {f.name for f in dataclasses.fields(lcls)}
    stray = sorted(set(given) - mkeys - lkeys)
    if stray:
        raise ConfigError(f"model.{stray[0]} does not apply to model {name!r}; its keys: "
                          f"{', '.join(sorted(mkeys | lkeys))}")
    model = {k: v for k, v in given.items() if k in mkeys}
    loss = {k: v for k, v in given.items() if k in lkeys}
    for cls, d in ((mcls, model), (lcls, loss)):
        try:
            cls.from_dict(d)  # type: ignore[attr-defined]
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"model {name!r}: {exc}") from None
    return model, loss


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
