"""The tail-hold label clash between a motion and the longer motion it begins: measured from
episodes whose commands are known by construction, and refused where it cannot be measured."""

from __future__ import annotations

import numpy as np
import pytest
from dava_core.analysis.label_clash import main, tail_clash
from dava_sim.dataset import Episode, write_dataset


def _episode(motion: str, length: int, speed_after: float, seed: int) -> Episode:
    """Arm commands ramp at 0.05 rad per step to step 60, then (longer ones) at ``speed_after``
    along the first joint; the observed joints equal the commands."""
    rng = np.random.default_rng(seed)
    t = np.arange(length, dtype=np.float32)
    action = np.zeros((length, 8), np.float32)
    action[:, 1] = 0.05 * np.minimum(t, 59)
    action[:, 0] = speed_after * np.maximum(t - 59, 0)
    action[:, 7] = rng.uniform(0, 0.08)  # the gripper is not part of the arm distance
    return Episode(motion=motion, image=np.zeros((length, 4, 4, 3), np.uint8), joint=action.copy(),
                   action=action, phase=np.zeros(length, np.int8), privileged={}, layout={},
                   seed=seed, name=f"{motion}-{seed}")


def test_the_clash_grows_with_the_longer_motions_commands_after_the_prefix() -> None:
    eps = [_episode("dragging", 60, 0.0, s) for s in range(3)] + \
          [_episode("consecutive", 120, 0.1, s) for s in range(3)] + \
          [_episode("picking", 60, 0.0, 9)]
    clash = tail_clash(eps, steps=12)
    assert clash.length == 60 and clash.start_gap == pytest.approx(0.0, abs=1e-6)
    # step 60 + k of the longer motion is 0.1 (k + 1) rad from the held rest
    np.testing.assert_allclose(clash.distance, 0.1 * np.arange(1, 13), rtol=1e-5)
    assert clash.typical_step == pytest.approx(0.05)
    assert "in typical steps" in "\n".join(clash.lines())
    # no clash where the longer motion stays at rest too
    calm = tail_clash([e for e in eps if e.motion == "dragging"] +
                      [_episode("consecutive", 120, 0.0, 5)])
    np.testing.assert_allclose(calm.distance, 0.0, atol=1e-6)


def test_what_cannot_be_measured_is_refused_with_the_reason(tmp_path, capsys) -> None:
    drag = [_episode("dragging", 60, 0.0, 0)]
    with pytest.raises(ValueError, match="no 'consecutive' episodes"):
        tail_clash(drag)
    with pytest.raises(ValueError, match="must run 12"):
        tail_clash(drag + [_episode("consecutive", 65, 0.1, 1)])
    with pytest.raises(ValueError, match="differ in length"):
        tail_clash(drag + [_episode("dragging", 61, 0.0, 2), _episode("consecutive", 120, 0.1, 3)])
    assert main([str(tmp_path / "none.h5")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_the_command_line_reads_a_dataset_file(tmp_path, capsys) -> None:
    attrs = dict(mujoco_version="3.17.0", control_hz=10, physics_dt=0.002, image_height=4,
                 image_width=4, camera={}, config={"seed": 0}, seed=0, phase_names=["neutral"])
    path = write_dataset(tmp_path / "d.h5", attrs, {"train": [
        _episode("dragging", 60, 0.0, 0), _episode("consecutive", 120, 0.1, 1)]})
    assert main([str(path), "--steps", "3"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 2 + 3 and out[-1].split()[:2] == ["62", "0.300"]
