"""Which runs are an experiment's fits (dava_core.experiments.fits): what dava-ensembles
groups and dava-eval --runs-of evaluates."""

from __future__ import annotations

import pandas as pd
import pytest
from dava_core.experiments.ensembles_cli import member_runs
from dava_core.experiments.fits import FitSelectionError, newest_fits


def _runs(*rows: dict) -> pd.DataFrame:
    base = {"status": "FINISHED", "source_run": "", "model": "active_layered", "seed": 0.0,
            "lever": "", "start_time": 0}
    return pd.DataFrame([{**base, "run_id": f"r{i}", **r} for i, r in enumerate(rows)])


def test_fits_are_the_newest_finished_training_runs_of_models() -> None:
    runs = _runs({"seed": 1.0, "start_time": 1}, {"seed": 1.0, "start_time": 2},  # r1 newer
                 {"seed": 0.0}, {"seed": 2.0, "status": "FAILED"},
                 {"seed": 3.0, "source_run": "r0"},  # an evaluation of r0's checkpoint
                 {"model": "expert"}, {"model": "vanilla_fcn", "seed": None})
    fits = newest_fits(runs)
    assert list(zip(fits["model"], fits["seed"], fits["run_id"], strict=True)) == [
        ("active_layered", 0, "r2"), ("active_layered", 1, "r1")]
    assert fits["seed"].dtype.kind == "i"
    assert member_runs(runs) == {"active_layered": [(0, "r2"), (1, "r1")]}


def test_fits_under_two_levers_or_missing_are_refused_naming_the_fix() -> None:
    runs = _runs({"lever": "a"}, {"lever": "b"}, {"seed": 1.0, "lever": "a"})
    with pytest.raises(FitSelectionError, match=r"seed 0 was fitted under several levers "
                                                r"\('a', 'b'\); choose one with --of-lever"):
        newest_fits(runs, lever_flag="--of-lever")
    with pytest.raises(FitSelectionError, match="choose one with --lever"):
        member_runs(runs)  # dava-ensembles no longer mixes levers silently
    assert list(newest_fits(runs, "a")["run_id"]) == ["r0", "r2"]
    with pytest.raises(FitSelectionError, match="no finished fit of active_layered seed 2, "
                                                "vanilla_fcn seed 0, vanilla_fcn seed 2"):
        newest_fits(runs, "a", models=["active_layered", "vanilla_fcn"], seeds=[0, 2])
    with pytest.raises(FitSelectionError, match=r"vanilla_fcn \(any seed\)"):
        newest_fits(runs, "b", models=["vanilla_fcn"])
