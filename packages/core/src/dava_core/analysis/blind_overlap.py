"""Where a model succeeds, against the blind reference: on the layouts the blind solves, and on
the ones it fails.

The blind reference (``dava_core.evaluation.mean_plan``) replays each motion's mean training
command sequence without looking: it solves the layouts that lie near the mean demonstration.
A model whose successes fall on the same layouts does what the blind does (one plan, with the
choice of the motion); a model that uses what it sees also solves layouts the blind fails. The
pooled counts of a lever table cannot tell the two apart; this table can. The trials of a seeded
layout set are the same layouts in every run (one ``trial`` index, one layout), which
:func:`split_by_reference` checks before it pairs them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd


class TrialMismatchError(ValueError):
    """Two evaluations' trials are not the same layouts: they cannot be paired."""


def split_by_reference(reference: pd.DataFrame, runs: Sequence[pd.DataFrame],
                       motion: str) -> dict[str, int | float]:
    """Pool ``runs`` (``trials.csv`` frames, one per seed) for ``motion`` against ``reference``.

    Returns ``on_solved`` / ``solved`` (the runs' successes and trials on the layouts the
    reference solves; ``solved`` counts every seed's trial) and ``on_failed`` / ``failed``, and
    ``p_more_on_failed``: one-sided Fisher p that the runs succeed *more* often where the
    reference fails than where it succeeds (small: success that the blind's layouts do not
    explain)."""
    ref = _motion_trials(reference, motion)
    solved_k = solved_n = failed_k = failed_n = 0
    for run in runs:
        got = _motion_trials(run, motion)
        if list(got.index) != list(ref.index) or not (got["layout"] == ref["layout"]).all():
            raise TrialMismatchError(f"{motion}: the trials are not the reference's layouts "
                                     "(another layout set, seed or trial count)")
        ok, ref_ok = got["success"].astype(bool), ref["success"].astype(bool)
        solved_k += int((ok & ref_ok).sum())
        solved_n += int(ref_ok.sum())
        failed_k += int((ok & ~ref_ok).sum())
        failed_n += int((~ref_ok).sum())
    p = float("nan")
    if solved_n and failed_n:
        from scipy.stats import fisher_exact

        table = [[failed_k, failed_n - failed_k], [solved_k, solved_n - solved_k]]
        p = float(fisher_exact(table, alternative="greater").pvalue)
    return dict(on_solved=solved_k, solved=solved_n, on_failed=failed_k, failed=failed_n,
                p_more_on_failed=p)


def _motion_trials(trials: pd.DataFrame, motion: str) -> pd.DataFrame:
    sub = trials[trials["motion"] == motion].set_index("trial").sort_index()
    if sub.empty:
        raise TrialMismatchError(f"{motion}: no trials")
    return sub


def overlap_frame(reference: pd.DataFrame, groups: Mapping[tuple[str, str], Sequence[pd.DataFrame]],
                  motions: Sequence[str]) -> pd.DataFrame:
    """One row per (lever, model, motion) of ``groups`` ({(lever, model): [trials per seed]})
    with :func:`split_by_reference`'s counts; a group whose trials are other layouts is left
    out (its motion has no row)."""
    rows = []
    for (lever, model), runs in sorted(groups.items()):
        for motion in motions:
            try:
                split = split_by_reference(reference, runs, motion)
            except TrialMismatchError:
                continue
            rows.append(dict(lever=lever, model=model, motion=motion, **split))
    return pd.DataFrame(rows)
