"""dava-layouts: seeded layout sets on disk, readable by the evaluator, with clear errors."""

from pathlib import Path

import pytest
from dava_sim.layouts import DISTANT_RANGE, load_layout_set, load_layouts, main, validate_layout


def test_writes_seeded_set_with_relocation(tmp_path: Path) -> None:
    out = tmp_path / "relocate.yaml"
    argv = ["--motion", "consecutive", "--n", "4", "--seed", "3", "--relocate-at", "62",
            "--out", str(out)]
    assert main(argv) == 0
    layouts = load_layouts(out)
    assert len(layouts) == 4
    for lay in layouts:
        validate_layout(lay)
        (event,) = lay.events
        assert event.step == 62 and DISTANT_RANGE.contains(event.x, event.y)
    again = tmp_path / "again.json"
    assert main([*argv[:-1], str(again)]) == 0
    assert [lay.to_dict() for lay in load_layouts(again)] == [lay.to_dict() for lay in layouts]


def test_the_file_records_its_motion(tmp_path: Path) -> None:
    for suffix in ("yaml", "json"):
        out = tmp_path / f"picks.{suffix}"
        assert main(["--motion", "picking", "--n", "2", "--seed", "5", "--out", str(out)]) == 0
        layouts, motion = load_layout_set(out)
        assert motion == "picking" and len(layouts) == 2


def test_tools_and_distractors(tmp_path: Path) -> None:
    out = tmp_path / "rake.yaml"
    assert main(["--motion", "dragging", "--n", "3", "--seed", "1", "--tool", "rake",
                 "--distractors", "l_hook", "--out", str(out)]) == 0
    assert all(lay.tool_names == ("rake", "l_hook") for lay in load_layouts(out))


@pytest.mark.parametrize("extra,match", [(["--tool", "hammer"], "unknown tool 'hammer'"),
                                         (["--n", "0"], "at least one")])
def test_bad_input_names_the_item_and_writes_nothing(tmp_path: Path, capsys, extra, match
                                                     ) -> None:
    out = tmp_path / "x.yaml"
    assert main(["--motion", "dragging", "--seed", "1", "--out", str(out), *extra]) == 2
    assert match in capsys.readouterr().err
    assert not out.exists()
