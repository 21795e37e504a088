"""A trial's config: the tune file's overrides, the command line's, the suggested values."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dava_core.experiments import config as dc

from .spec import SUCCESS_RATE, TuneError, TuneSpec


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


# A rollout objective chooses, so it is measured where every choice is made: the selection
# layouts (docs/evaluation.md). The test layouts are for the committed tables only.
SELECTION = "eval.layout_set=selection"


def study_overrides(spec: TuneSpec, *lists: Sequence[str]) -> list[str]:
    """The overrides of a trial: the tune file's, then ``lists`` (the command line's, the
    suggested values), a later one replacing an earlier one of the same key; a rollout
    objective starts from ``eval.layout_set=selection``."""
    first = [SELECTION] if spec.rollout_objective else []
    return merge_overrides(first, spec.overrides, *lists)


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
    dc.register_model_configs()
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
    (:func:`dava_core.experiments.config.validate`, the dataset too unless ``check_dataset`` is
    false). Returns the base config."""
    base_overrides = study_overrides(spec, extra)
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
    if spec.rollout_objective and base.eval.layouts is None and base.eval.layout_set == "test":
        raise TuneError(f"objective {spec.objective} on eval.layout_set=test: the test layouts "
                        "are for the committed tables only, a search chooses on the selection "
                        "layouts (docs/evaluation.md); drop eval.layout_set=test from the tune "
                        "file's overrides and the command line")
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
    if cfg.model.name in dc.REFERENCES:
        raise TuneError(f"{what}: model={cfg.model.name} has nothing to tune (a reference cell "
                        "is not trained)")
