"""Which runs of an experiment are its fits: what ``dava-ensembles`` groups into ensembles and
``dava-eval --runs-of`` evaluates.

A fit is a FINISHED training run (no ``dava.source_run``: it owns its checkpoint, unlike a
tracked evaluation of another run's) of a model, not a reference, with an integer seed; a model
and seed trained again count once, by their newest run. An experiment that holds fits of one
model and seed under several levers (``levers-quick``) is ambiguous without a lever: refused,
naming the levers, rather than mixing them silently.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from dava_core.experiments import tracking as tr


class FitSelectionError(ValueError):
    """The fits asked for are ambiguous or missing; the message names the fix."""


def newest_fits(runs: pd.DataFrame, lever: str | None = None,
                models: Sequence[str] | None = None, seeds: Sequence[int] | None = None,
                lever_flag: str = "--lever") -> pd.DataFrame:
    """The fits among ``runs`` (rows of :func:`dava_core.experiments.report.load_runs`):
    one row per model and seed (columns as ``runs``, ``seed`` an int), sorted by model and
    seed; only ``lever``'s (``None``: any, if one per model and seed), ``models``' and
    ``seeds``' (``None``: all). Every asked model and seed must have a fit. ``lever_flag``:
    the option that chooses a lever, named in the error."""
    ok = runs[(runs["status"] == "FINISHED") & (runs["source_run"].astype(str) == "")
              & ~runs["model"].isin(tr.REFERENCES) & runs["seed"].notna()]
    if lever is not None:
        ok = ok[ok["lever"] == lever]
    if models:
        ok = ok[ok["model"].isin(models)]
    if seeds:
        ok = ok[ok["seed"].isin(seeds)]
    ok = ok.assign(seed=ok["seed"].astype(int))
    levers = ok.groupby(["model", "seed"])["lever"].nunique()
    if (levers > 1).any():
        model, seed = levers[levers > 1].index[0]
        found = sorted(set(ok[(ok["model"] == model) & (ok["seed"] == seed)]["lever"]))
        raise FitSelectionError(f"{model} seed {seed} was fitted under several levers "
                                f"({', '.join(repr(x) for x in found)}); choose one with "
                                f"{lever_flag}")
    have = set(zip(ok["model"], ok["seed"], strict=True))
    missing = []
    for m in models or sorted({m for m, _ in have}):
        fitted = sorted(s for m2, s in have if m2 == m)
        if not fitted and not seeds:
            missing.append(f"{m} (any seed)")
        missing += [f"{m} seed {s}" for s in seeds or () if s not in fitted]
    if missing:
        raise FitSelectionError(f"no finished fit of {', '.join(missing)}")
    newest = ok.sort_values("start_time", ascending=False).drop_duplicates(["model", "seed"])
    return newest.sort_values(["model", "seed"]).reset_index(drop=True)
