"""Bad input fails with one clear error before any trial runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from dava_core.evaluation.rollout import evaluate, protocol_layouts, run_protocol
from dava_core.experiments.evaluate_cli import main
from dava_sim.layouts import Layout, LayoutError, save_layouts


class Spy:
    """Records whether the evaluator ever started a trial."""

    def __init__(self, joint_dim: int = 8) -> None:
        self.joint_dim = joint_dim
        self.calls = 0

    def reset(self, batch_size: int) -> None:
        self.calls += 1

    def step(self, image: np.ndarray, joint: np.ndarray) -> tuple[np.ndarray, dict]:
        self.calls += 1
        return joint, {}


def _cli_fails(args: list[str], tmp_path: Path, capsys, needle: str) -> None:
    out = tmp_path / "eval"
    rc = main([*args, "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("dava-eval: error:") and needle in err, err
    assert not out.exists()  # nothing ran, nothing written


def test_missing_checkpoint(tmp_path, capsys) -> None:
    _cli_fails(["--checkpoint", str(tmp_path / "nope.ckpt")], tmp_path, capsys, "does not exist")


def test_truncated_checkpoint(tiny_checkpoint, tmp_path, capsys) -> None:
    bad = tmp_path / "truncated.ckpt"
    data = tiny_checkpoint.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    _cli_fails(["--checkpoint", str(bad)], tmp_path, capsys, "cannot be read")


def test_checkpoint_of_another_model_class(tiny_checkpoint, tmp_path, capsys) -> None:
    ckpt = torch.load(tiny_checkpoint, weights_only=True)
    ckpt["dava"]["class"] = "someone_else.models.OtherModule"
    bad = tmp_path / "other_class.ckpt"
    torch.save(ckpt, bad)
    _cli_fails(["--checkpoint", str(bad)], tmp_path, capsys, "OtherModule")


def test_checkpoint_of_another_joint_dimension(tiny_checkpoint, tmp_path, capsys) -> None:
    from dava_core.models.registry import build_module

    ckpt = torch.load(tiny_checkpoint, weights_only=True)
    module = build_module("active_layered", joint_dim=6, image_size=[32, 32])
    ckpt["state_dict"] = module.state_dict()
    ckpt["hyper_parameters"] = dict(module.hparams)
    bad = tmp_path / "six_joints.ckpt"
    torch.save(ckpt, bad)
    _cli_fails(["--checkpoint", str(bad)], tmp_path, capsys, "6 joints")


def test_layout_file_that_does_not_parse(tmp_path, capsys) -> None:
    bad = tmp_path / "broken.yaml"
    bad.write_text("layouts: [ {object_x: 0.45, object_y: [\n")
    _cli_fails(["--expert", "--layouts", str(bad)], tmp_path, capsys, "broken.yaml")
    bad_record = tmp_path / "record.json"
    bad_record.write_text('{"layouts": [{"object_y": 0.0}]}')
    _cli_fails(["--expert", "--layouts", str(bad_record)], tmp_path, capsys, "object_x")


def test_layout_out_of_the_workspace(tmp_path, capsys) -> None:
    far = tmp_path / "far.yaml"
    save_layouts(far, [Layout(0.45, 0.0), Layout(1.4, 0.0)])
    _cli_fails(["--expert", "--layouts", f"picking={far}", "--motions", "picking"], tmp_path,
               capsys, "outside the reachable workspace")


def test_layout_spec_errors(tmp_path, capsys) -> None:
    good = tmp_path / "good.yaml"
    save_layouts(good, [Layout(0.45, 0.0)])
    _cli_fails(["--expert", "--layouts", f"juggling={good}"], tmp_path, capsys, "juggling")
    _cli_fails(["--expert", "--layouts", f"picking={good}"], tmp_path, capsys, "dragging")
    _cli_fails(["--expert", "--layouts", str(tmp_path / "absent.yaml")], tmp_path, capsys,
               "does not exist")


def test_closed_loop_input_flags_are_named(tmp_path, capsys) -> None:
    """The flags' messages come from the policy's own check, in the flags' names."""
    _cli_fails(["--expert", "--joint-feedback", "1.5"], tmp_path, capsys,
               "--joint-feedback=1.5: must be in [0, 1]")
    _cli_fails(["--expert", "--joint-input", "held", "--joint-feedback", "0.5"], tmp_path, capsys,
               "leave --joint-feedback at 1")


def test_a_layout_file_that_records_its_motion_is_checked_against_it(tmp_path, capsys) -> None:
    from dava_core.experiments.evaluate_cli import parse_layout_specs

    picks = tmp_path / "picks.yaml"
    save_layouts(picks, [Layout(0.45, 0.0)], motion="picking")
    layouts, motions = parse_layout_specs([str(picks)], ["picking", "dragging", "consecutive"])
    assert motions == ["picking"] and list(layouts) == ["picking"]  # evaluated for picking only
    _cli_fails(["--expert", "--layouts", f"dragging={picks}"], tmp_path, capsys,
               f"holds picking layouts, not dragging; pass picking={picks}")
    _cli_fails(["--expert", "--layouts", str(picks), "--motions", "dragging"], tmp_path, capsys,
               "add picking to the motions")


def test_evaluate_checks_every_layout_first() -> None:
    spy = Spy()
    layouts = [*protocol_layouts(0, 2, ["picking"])["picking"], Layout(0.45, 0.9)]
    with pytest.raises(LayoutError, match=r"picking layouts\[2\]"):
        evaluate(spy, layouts, "picking", progress=False)
    with pytest.raises(LayoutError, match="dragging layouts"):
        run_protocol(spy, 0, motions=["picking", "dragging"],
                     layouts={"picking": layouts[:2], "dragging": [Layout(0.2, 0.0)]},
                     progress=False)
    assert spy.calls == 0


def test_evaluate_rejects_bad_policy_and_arguments() -> None:
    layouts = protocol_layouts(0, 1, ["picking"])["picking"]
    with pytest.raises(ValueError, match="6 joints"):
        evaluate(Spy(joint_dim=6), layouts, "picking", progress=False)
    with pytest.raises(ValueError, match="unknown motion"):
        evaluate(Spy(), layouts, "pouring", progress=False)
    with pytest.raises(ValueError, match="horizon"):
        evaluate(Spy(), layouts, "picking", horizon=0, progress=False)
    with pytest.raises(ValueError, match="evaluation seed"):
        protocol_layouts(4000)
    with pytest.raises(TypeError, match="not a Policy"):
        evaluate(object(), layouts, "picking", progress=False)  # type: ignore[arg-type]


def test_policy_returning_a_wrong_shape_is_named() -> None:
    class Bad(Spy):
        def step(self, image, joint):
            return joint[:, :7], {}

    with pytest.raises(ValueError, match=r"shape \(1, 7\).*expected \(1, 8\)"):
        evaluate(Bad(), protocol_layouts(0, 1, ["picking"])["picking"], "picking",
                 horizon=2, progress=False)
