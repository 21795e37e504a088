"""Model registry: name -> builder of a :class:`SequenceLightningModule`.

``build_module(name, **cfg)`` calls ``builder(model_name=name, **cfg)`` with the base's
constructor arguments (``joint_dim``, ``model``, ``loss``, ``lr``, ``normalizer``,
``image_size``); a class is a valid builder. Models register on import: the core family from
``dava_core.models.family``, the baselines from ``dava_baselines`` (imported lazily if installed),
and any package declaring an entry point in group ``dava.models`` (loading it must register).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dava_core.models.lightning_module import SequenceLightningModule

Builder = Callable[..., "SequenceLightningModule"]

_REGISTRY: dict[str, Builder] = {}
_PLUGIN_ERRORS: dict[str, str] = {}
_PLUGINS_LOADED = False
_PLUGIN_MODULES = ("dava_core.models.family", "dava_baselines")
ENTRY_POINT_GROUP = "dava.models"


def register_model(name: str, builder: Builder, *, overwrite: bool = False) -> Builder:
    """Register ``builder`` under ``name``; re-registering the same builder is a no-op."""
    if not name or not isinstance(name, str):
        raise ValueError(f"model name must be a non-empty string, got {name!r}")
    old = _REGISTRY.get(name)
    if old is not None and old is not builder and not overwrite:
        raise ValueError(f"model {name!r} is already registered ({old!r}); "
                         "pass overwrite=True to replace it")
    _REGISTRY[name] = builder
    return builder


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


def build_module(name: str, **cfg: Any) -> SequenceLightningModule:
    """Build the Lightning module registered as ``name`` (``ValueError`` if unknown)."""
    cfg.pop("model_name", None)  # hparams of a checkpoint carry it; the name given wins
    return get_builder(name)(model_name=name, **cfg)
