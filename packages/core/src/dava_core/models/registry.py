"""Model registry: name -> builder of a :class:`SequenceLightningModule`, and what the reports
need to know of it (:class:`ModelInfo`: its column label, whether it has attention heads, its
place in the paper's Table I). This is the one list of models: the table's columns
(``dava_core.experiments.report.columns``), the sweep's cells (``experiments.config``) and the
attention-roles report's models all come from it.

``build_module(name, **cfg)`` calls ``builder(model_name=name, **cfg)`` with the base's
constructor arguments (``joint_dim``, ``model``, ``loss``, ``lr``, ``normalizer``,
``image_size``); a class is a valid builder. A builder names its config dataclasses as
``model_config_cls`` / ``loss_config_cls`` (:func:`config_classes`): they are the model's
typed keys, in the Hydra ``model`` group too. Models register on import: the core family from
``dava_core.models.family``, the baselines from ``dava_baselines`` (imported lazily if installed),
and any package declaring an entry point in group ``dava.models`` (loading it must register).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dava_core.models.lightning_module import SequenceLightningModule

Builder = Callable[..., "SequenceLightningModule"]



@dataclass(frozen=True)
class ModelInfo:
    """What the reports know of a registered model."""

    name: str
    label: str  # the report's column header ("Active+Layered")
    has_attention: bool = True  # heads whose roles ``dava-report --roles`` reads
    table_position: int | None = None  # column of Table I (0 = first); None: not in the table


_REGISTRY: dict[str, Builder] = {}
_INFO: dict[str, ModelInfo] = {}
_PLUGIN_ERRORS: dict[str, str] = {}
_PLUGINS_LOADED = False
_PLUGIN_MODULES = ("dava_core.models.family", "dava_baselines")
ENTRY_POINT_GROUP = "dava.models"


def register_model(name: str, builder: Builder, *, label: str | None = None,
                   has_attention: bool = True, table_position: int | None = None,
                   overwrite: bool = False) -> Builder:
    """Register ``builder`` under ``name``; re-registering the same builder is a no-op.

    ``label``: the report's column header (default: ``name``); ``has_attention``: the model
    has heads whose roles the attention-roles report reads; ``table_position``: its column in
    Table I (ties ordered by name; None: trained and evaluated on request, not in the table)."""
    if not name or not isinstance(name, str):
        raise ValueError(f"model name must be a non-empty string, got {name!r}")
    if table_position is not None and (isinstance(table_position, bool)
                                       or not isinstance(table_position, int)):
        raise ValueError(f"table_position of model {name!r} must be an int or None, got "
                         f"{table_position!r}")
    old = _REGISTRY.get(name)
    if old is not None and old is not builder and not overwrite:
        raise ValueError(f"model {name!r} is already registered ({old!r}); "
                         "pass overwrite=True to replace it")
    _REGISTRY[name] = builder
    _INFO[name] = ModelInfo(name, label or name, bool(has_attention), table_position)
    return builder


def unregister_model(name: str) -> None:
    """Remove ``name`` (a test's or a notebook's temporary model); unknown names are ignored."""
    _REGISTRY.pop(name, None)
    _INFO.pop(name, None)


def model_info(name: str) -> ModelInfo:
    """The registered :class:`ModelInfo` of ``name`` (``ValueError`` if unknown)."""
    get_builder(name)
    return _INFO[name]


def table_models() -> tuple[str, ...]:
    """The models of Table I, in column order."""
    _load_plugins()
    placed = [i for i in _INFO.values() if i.table_position is not None]
    return tuple(i.name for i in sorted(placed, key=lambda i: (i.table_position, i.name)))


def _load_plugins() -> None:
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for mod in _PLUGIN_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:  # the plugin exists but is broken: say so, don't hide it
                _PLUGIN_ERRORS[mod] = repr(exc)
                warnings.warn(f"dava: importing {mod} failed: {exc!r}", stacklevel=3)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the core
            _PLUGIN_ERRORS[mod] = repr(exc)
            warnings.warn(f"dava: importing {mod} failed: {exc!r}", stacklevel=3)
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001
            _PLUGIN_ERRORS[ep.value] = repr(exc)
            warnings.warn(f"dava: entry point {ep.value} failed: {exc!r}", stacklevel=3)


def available_models() -> list[str]:
    """Sorted registered names (after importing the known plugins)."""
    _load_plugins()
    return sorted(_REGISTRY)


def get_builder(name: str) -> Builder:
    _load_plugins()
    if name not in _REGISTRY:
        msg = f"unknown model {name!r}; valid names: {', '.join(sorted(_REGISTRY))}"
        if _PLUGIN_ERRORS:
            msg += f" (plugins that failed to import: {_PLUGIN_ERRORS})"
        raise ValueError(msg)
    return _REGISTRY[name]


def config_classes(name: str) -> tuple[type, type]:
    """The (network, loss) config dataclasses of model ``name``: its builder's
    ``model_config_cls`` / ``loss_config_cls`` (``ValueError`` if unknown or undeclared)."""
    builder = get_builder(name)
    mcls, lcls = (getattr(builder, "model_config_cls", None),
                  getattr(builder, "loss_config_cls", None))
    if mcls is None or lcls is None:
        raise ValueError(f"model {name!r} ({builder!r}) declares no model_config_cls / "
                         "loss_config_cls, so its keys cannot be checked; give the builder "
                         "both (docs/adding-a-model.md)")
    return mcls, lcls


def split_model_keys(name: str, keys: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``{key: value}`` of model ``name`` (one flat dict, as in the Hydra ``model`` group) ->
    the ``(model, loss)`` dicts :func:`build_module` takes, each key sent to the config class
    that has it and both checked by that class (unknown keys, value checks). Null values mean
    "the default" and are dropped. ``ValueError`` names the first bad key."""
    mcls, lcls = config_classes(name)
    given = {str(k): v for k, v in keys.items() if k != "name" and v is not None}
    mkeys = {f.name for f in fields(mcls)}
    lkeys = {f.name for f in fields(lcls)}
    stray = sorted(set(given) - mkeys - lkeys)
    if stray:
        raise ValueError(f"model.{stray[0]} does not apply to model {name!r}; its keys: "
                         f"{', '.join(sorted(mkeys | lkeys))}")
    model = {k: v for k, v in given.items() if k in mkeys}
    loss = {k: v for k, v in given.items() if k in lkeys}
    for cls, d in ((mcls, model), (lcls, loss)):
        try:
            cls.from_dict(d)  # type: ignore[attr-defined]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"model.{exc} (model {name!r})") from None
    return model, loss


def model_defaults(name: str) -> dict[str, Any]:
    """Every key of model ``name`` at its default (the builder's ``model_defaults`` first,
    e.g. a variant's fixed query/predictor, then the config classes' own)."""
    builder = get_builder(name)
    out: dict[str, Any] = {}
    for cls in config_classes(name):
        out.update(cls.from_dict({}).to_dict())  # type: ignore[attr-defined]
    out.update(getattr(builder, "model_defaults", {}) or {})
    return out


def build_module(name: str, **cfg: Any) -> SequenceLightningModule:
    """Build the Lightning module registered as ``name`` (``ValueError`` if unknown)."""
    cfg.pop("model_name", None)  # hparams of a checkpoint carry it; the name given wins
    return get_builder(name)(model_name=name, **cfg)
