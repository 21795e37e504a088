"""Plain-dict round trip for the models' frozen config dataclasses (core and baselines).

Hyperparameters travel as plain dicts (Lightning hparams, YAML, ``weights_only`` checkpoints):
:meth:`PlainConfig.from_dict` rejects unknown keys with the valid ones listed, fills defaults
and turns lists into tuples; :meth:`PlainConfig.to_dict` gives lists back.
"""

from __future__ import annotations

import typing
from dataclasses import asdict, fields
from typing import Any, ClassVar, TypeVar

C = TypeVar("C", bound="PlainConfig")


class PlainConfig:
    """Mixin for ``@dataclass(frozen=True)`` configs. ``config_label`` names the config in
    errors (default: the class name)."""

    config_label: ClassVar[str] = ""

    @classmethod
    def from_dict(cls: type[C], d: dict[str, Any] | None) -> C:
        d = dict(d or {})
        known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(d) - known)
        if unknown:
            label = cls.config_label or cls.__name__
            raise ValueError(f"unknown {label} key(s) {unknown}; valid: {sorted(known)}")
        hints = typing.get_type_hints(cls)
        for key, value in d.items():
            if typing.get_origin(hints[key]) is tuple and value is not None:
                kind = typing.get_args(hints[key])[0]  # tuple[int, ...], tuple[str, ...]
                d[key] = tuple(kind(v) for v in value)
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        """Plain types (lists, not tuples)."""
        return {k: list(v) if isinstance(v, tuple) else v
                for k, v in asdict(self).items()}  # type: ignore[call-overload]


def check_signs(cfg: Any, positive: tuple[str, ...] = (),
                non_negative: tuple[str, ...] = ()) -> None:
    """``ValueError`` naming the first of ``cfg``'s fields in ``positive`` that is not > 0, or
    in ``non_negative`` that is < 0 (a config's ``__post_init__`` calls this)."""
    for key in positive:
        value = getattr(cfg, key)
        if value is not None and not value > 0:
            raise ValueError(f"{key} must be > 0, got {value}")
    for key in non_negative:
        value = getattr(cfg, key)
        if value is not None and not value >= 0:
            raise ValueError(f"{key} must be >= 0, got {value}")
