"""The generalisation conditions and their table (the end-to-end run on trained smoke models is
in tests/experiments/test_e2e.py)."""

from __future__ import annotations

import pandas as pd
import pytest
from dava_core.experiments.generalisation import (
    CONDITIONS,
    RELOCATE_STEP,
    condition_layouts,
    parse_conditions,
    table_frame,
)
from dava_core.experiments.report import ReportError
from dava_sim.layouts import TRAINED_TOOL, validate_layout


def test_each_condition_builds_the_layouts_it_names() -> None:
    assert set(CONDITIONS) == {"tool:l_hook", "tool:rake", "tool:long_t", "distractors",
                               "relocation"}
    for key, cond in CONDITIONS.items():
        lays = condition_layouts(cond, 4, seed=3000)
        assert len(lays) == 4
        for lay in lays:
            validate_layout(lay)
            names = [t.name for t in lay.tools]
            if key.startswith("tool:"):
                assert names == [key.split(":")[1]]  # the untrained tool alone
            elif key == "distractors":
                assert names[0] == TRAINED_TOOL and len(names) == 3
            else:
                assert names == [TRAINED_TOOL]
                (event,) = lay.events
                assert event.step == RELOCATE_STEP and event.x > 0.6  # back to distant
        # seeded: the same layouts for every model; conditions do not share layouts
        again = condition_layouts(cond, 4, seed=3000)
        assert [lay.to_dict() for lay in again] == [lay.to_dict() for lay in lays]
    a = condition_layouts(CONDITIONS["tool:rake"], 2, 3000)[0]
    b = condition_layouts(CONDITIONS["tool:l_hook"], 2, 3000)[0]
    assert (a.object_x, a.object_y) != (b.object_x, b.object_y)
    assert CONDITIONS["relocation"].horizon_motion == "consecutive"


def test_unknown_condition_names_the_valid_ones() -> None:
    with pytest.raises(ReportError, match="tool:rake"):
        parse_conditions(["tool:spoon"])
    assert [c.key for c in parse_conditions(["relocation"])] == ["relocation"]


def test_table_pools_seeds_and_gives_wilson_intervals() -> None:
    rows = pd.DataFrame([
        {"model": "active_layered", "seed": 0, "condition": "tool:rake", "label": "rake",
         "k": 3, "n": 10, "source_run": "a"},
        {"model": "active_layered", "seed": 1, "condition": "tool:rake", "label": "rake",
         "k": 5, "n": 10, "source_run": "b"},
        {"model": "expert", "seed": 0, "condition": "tool:rake", "label": "rake",
         "k": 10, "n": 10, "source_run": "c"},
    ])
    table = table_frame(rows)
    assert list(table.columns) == ["Active+Layered", "Expert"]
    assert table.loc["rake", "Active+Layered"] == "8/20 [22%, 61%]"
    assert table.loc["rake", "Expert"] == "10/10 [72%, 100%]"
