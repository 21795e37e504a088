"""Training/test layouts, files, and the bad-layout errors."""

from pathlib import Path

import numpy as np
import pytest
from dava_sim.layouts import (
    CLOSE_POSITIONS,
    CLOSE_RANGE,
    DISTANT_POSITIONS,
    DISTANT_RANGE,
    MIN_TEST_DISTANCE,
    MOTIONS,
    TOOL_POSITIONS,
    Layout,
    LayoutError,
    RelocateEvent,
    ToolPlacement,
    load_layouts,
    sample_test_layouts,
    save_layouts,
    training_layouts,
    validate_layout,
)


@pytest.mark.parametrize("motion", MOTIONS)
def test_training_layouts(motion: str) -> None:
    lays = training_layouts(motion)
    assert len(lays) == 12
    objects = CLOSE_POSITIONS if motion == "picking" else DISTANT_POSITIONS
    assert {(lay.object_x, lay.object_y) for lay in lays} == set(objects)
    assert {(lay.tools[0].x, lay.tools[0].y) for lay in lays} == set(TOOL_POSITIONS)
    for lay in lays:
        validate_layout(lay)
    jittered = training_layouts(motion, jitter=0.005, rng=np.random.default_rng(1))
    assert jittered[0].object_x != lays[0].object_x


@pytest.mark.parametrize("motion", MOTIONS)
def test_test_layouts_are_untrained_and_seeded(motion: str) -> None:
    lays = sample_test_layouts(motion, 30, seed=7)
    assert len(lays) == 30
    objects = CLOSE_POSITIONS if motion == "picking" else DISTANT_POSITIONS
    region = CLOSE_RANGE if motion == "picking" else DISTANT_RANGE
    for lay in lays:
        assert region.contains(lay.object_x, lay.object_y)
        for q in objects:
            assert np.hypot(lay.object_x - q[0], lay.object_y - q[1]) >= MIN_TEST_DISTANCE
        for q in TOOL_POSITIONS:
            assert np.hypot(lay.tools[0].x - q[0], lay.tools[0].y - q[1]) >= MIN_TEST_DISTANCE
    assert sample_test_layouts(motion, 30, seed=7) == lays
    assert sample_test_layouts(motion, 30, seed=8) != lays


def test_distractors_are_valid() -> None:
    lays = sample_test_layouts("dragging", 5, seed=3, distractors=("rake", "l_hook"))
    for lay in lays:
        assert lay.tool_names == ("squeegee", "rake", "l_hook")
        validate_layout(lay)


@pytest.mark.parametrize("suffix", [".yaml", ".yml", ".json"])
def test_save_load_roundtrip(tmp_path: Path, suffix: str) -> None:
    lays = training_layouts("dragging")[:3]
    lays[0].events.append(RelocateEvent(step=40, x=0.66, y=0.0))
    path = tmp_path / f"set{suffix}"
    save_layouts(path, lays)
    assert load_layouts(path) == lays
    assert Layout.from_dict(lays[0].to_dict()) == lays[0]


def test_bad_suffix(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=".yaml"):
        save_layouts(tmp_path / "x.txt", [])


def _base() -> Layout:
    return Layout(0.45, 0.0, [ToolPlacement("squeegee", 0.44, 0.26, 0.0)])


def test_outside_workspace_names_object() -> None:
    lay = _base()
    lay.object_x = 1.2
    with pytest.raises(LayoutError, match="object .* outside the reachable workspace"):
        validate_layout(lay)


def test_tool_outside_workspace_names_tool() -> None:
    lay = _base()
    lay.tools[0].y = -0.9
    with pytest.raises(LayoutError, match=r"tools\[0\] \(squeegee\).*outside"):
        validate_layout(lay)


def test_overlap_object_and_tool() -> None:
    lay = Layout(0.64, 0.0, [ToolPlacement("squeegee", 0.44, 0.0, 0.0)])  # on the blade
    with pytest.raises(LayoutError, match=r"tools\[0\] \(squeegee\) overlaps the object"):
        validate_layout(lay)
    # under the bar is fine: the bar runs above the bottle
    validate_layout(Layout(0.54, 0.0, [ToolPlacement("squeegee", 0.44, 0.0, 0.0)]))


def test_overlap_two_tools() -> None:
    lay = _base()
    lay.tools.append(ToolPlacement("rake", 0.45, 0.27, 0.0))
    with pytest.raises(LayoutError, match=r"tools\[1\] \(rake\) overlaps tools\[0\]"):
        validate_layout(lay)


def test_unknown_tool_in_layout_lists_names() -> None:
    lay = _base()
    lay.tools[0].name = "spatula"
    with pytest.raises(LayoutError, match="spatula.*squeegee, l_hook, rake, long_t"):
        validate_layout(lay)


def test_bad_layout_file_names_layout(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    lays = training_layouts("picking")[:2]
    lays[1].object_x = 2.0
    save_layouts(path, lays)
    with pytest.raises(LayoutError, match="layout 1: object"):
        load_layouts(path)
    (tmp_path / "bad2.json").write_text('{"layouts": [{"object_y": 0.0}]}')
    with pytest.raises(LayoutError, match="malformed"):
        load_layouts(tmp_path / "bad2.json")


def test_bad_event() -> None:
    lay = _base()
    lay.events.append(RelocateEvent(step=3, x=3.0, y=0.0))
    with pytest.raises(LayoutError, match=r"events\[0\]"):
        validate_layout(lay)
