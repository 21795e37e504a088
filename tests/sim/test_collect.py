"""dava-collect end to end on a few real MuJoCo episodes: determinism, atomicity, bad input."""

from pathlib import Path

import dava_sim.collect as collect_mod
import numpy as np
import pytest
from dava_sim.collect import CollectConfig, collect, main
from dava_sim.dataset import array_checksum, read_dataset
from dava_sim.viewer import contact_sheet, find_episode, write_video
from dava_sim.viewer import main as view_main
from PIL import Image, ImageSequence


def small(out: Path, seed: int = 0) -> CollectConfig:
    return CollectConfig(out=out, seed=seed, image_size=32, motions=("picking",), limit=2,
                         val_per_motion=1)


@pytest.fixture(scope="module")
def two_same_seed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("collect")
    return collect(small(d / "a.h5"), progress=False), collect(small(d / "b.h5"), progress=False)


def test_dataset_has_contract_fields(two_same_seed: tuple[Path, Path]) -> None:
    ds = read_dataset(two_same_seed[0])
    assert [len(ds.splits[s]) for s in ("train", "val")] == [2, 1]
    ep = ds.splits["train"][0]
    assert ep.image.shape == (60, 32, 32, 3) and ep.joint.shape == (60, 8)
    assert set(ep.privileged) >= {"gripper_tip", "object_uv", "tool_blade", "tool_handle_uv"}
    assert ds.attrs["mujoco_version"] and ds.attrs["camera"]["width"] == 32
    assert ds.phase_names[ep.phase[0]] == "neutral" == ds.phase_names[ep.phase[-1]]
    assert ep.success


def test_same_seed_identical_other_seed_differs(two_same_seed: tuple[Path, Path],
                                                tmp_path: Path) -> None:
    a, b = two_same_seed
    assert array_checksum(a) == array_checksum(b)
    c = collect(small(tmp_path / "c.h5", seed=1), progress=False)
    assert array_checksum(a) != array_checksum(c)
    ja = read_dataset(a).splits["train"][0].joint
    jc = read_dataset(c).splits["train"][0].joint
    assert not np.array_equal(ja, jc)


def test_expert_failure_leaves_no_partial_file(tmp_path: Path, monkeypatch) -> None:
    real, calls = collect_mod.run_episode, []

    def fail_second(*args, **kwargs):  # the real episode, judged a failure the second time
        rec = real(*args, **kwargs)
        calls.append(1)
        rec["success"] = rec["success"] and len(calls) < 2
        return rec

    monkeypatch.setattr(collect_mod, "run_episode", fail_second)
    with pytest.raises(RuntimeError, match="expert failed"):
        collect(small(tmp_path / "d.h5"), progress=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "field,value,match",
    [("image_size", 4, "image_size"), ("motions", ("juggling",), "juggling"),
     ("jitter", -1.0, "jitter"), ("out", Path("x.txt"), ".h5"), ("limit", 13, "limit"),
     ("action_noise", 0.5, "action_noise"), ("demos_per_layout", 0, "demos_per_layout")],
)
def test_bad_config_is_refused_before_work(tmp_path: Path, field: str, value, match: str) -> None:
    cfg = CollectConfig(**{"out": tmp_path / "d.h5", field: value})
    with pytest.raises(ValueError, match=match):
        collect(cfg, progress=False)
    assert not (tmp_path / "d.h5").exists()


def test_cli_errors_cleanly_and_skips_up_to_date(two_same_seed: tuple[Path, Path], capsys,
                                                 tmp_path: Path, monkeypatch) -> None:
    assert main(["--motions", "juggling", "--out", str(tmp_path / "x.h5")]) == 2
    assert "unknown motion" in capsys.readouterr().err
    a = two_same_seed[0]
    before = a.stat().st_mtime_ns
    argv = ["--out", str(a), "--image-size", "32", "--motions", "picking", "--limit", "2",
            "--val-per-motion", "1", "--skip-existing", "--quiet"]
    assert main(argv) == 0
    assert a.stat().st_mtime_ns == before
    assert "kept up-to-date" in capsys.readouterr().out
    # a dataset made by other simulator code is stale even with the same config
    monkeypatch.setattr(collect_mod, "sim_source_hash", lambda: "0" * 16)
    assert not collect_mod.is_up_to_date(small(a))


def test_viewer_sheet_and_video(two_same_seed: tuple[Path, Path], tmp_path: Path) -> None:
    import imageio.v2 as imageio

    ds = read_dataset(two_same_seed[0])
    sheet = contact_sheet(ds, per_row=5, scale=2)
    assert sheet.ndim == 3 and sheet.shape[1] > 5 * 64
    ep = find_episode(ds, "train/ep_0001")
    assert ep is ds.splits["train"][1]
    video = write_video(np.repeat(np.repeat(ep.image, 2, 1), 2, 2), tmp_path / "ep.mp4")
    assert imageio.get_reader(video).count_frames() == ep.length
    gif = write_video(ep.image, tmp_path / "ep.gif", fps=10)
    # GIF encoders merge repeated frames into one longer frame: compare the play time.
    with Image.open(gif) as im:
        total_ms = sum(f.info.get("duration", 0) for f in ImageSequence.Iterator(im))
    assert total_ms == pytest.approx(ep.length * 100, abs=ep.length)
    assert view_main([str(two_same_seed[0]), "--episode", "train/ep_0099",
                      "--video", str(tmp_path / "x.mp4")]) == 2


def test_validation_layouts_do_not_depend_on_the_other_motions() -> None:
    """A dragging-only dataset validates on the same layouts as the full one's dragging, the
    layouts the success curve (dava_core.evaluation.success_curve) evaluates on."""
    from dava_sim.collect import CollectConfig, _episode_plan

    full = _episode_plan(CollectConfig(out="x.h5", limit=1, val_per_motion=2))["val"]
    drag = _episode_plan(CollectConfig(out="x.h5", limit=1, val_per_motion=2,
                                       motions=("dragging",)))["val"]
    full_drag = [ep.layout.to_dict() for ep in full if ep.motion == "dragging"]
    assert [ep.layout.to_dict() for ep in drag] == full_drag and len(full_drag) == 2


def test_perturbed_demos_per_layout(tmp_path: Path) -> None:
    """--demos-per-layout 2 --action-noise: twice the train episodes, each at its own jittered
    place, labels = the plan (the executed, perturbed command is not recorded); validation
    episodes stay clean; the same config gives the same file."""
    cfg = CollectConfig(out=tmp_path / "n.h5", image_size=32, motions=("picking",), limit=2,
                        val_per_motion=1, demos_per_layout=2, action_noise=0.05)
    path = collect(cfg, progress=False)
    ds = read_dataset(path)
    train = ds.splits["train"]
    assert len(train) == 4 and len(ds.splits["val"]) == 1
    places = {(round(e.layout["object_x"], 4), round(e.layout["object_y"], 4)) for e in train}
    assert len(places) == 4
    assert all(e.success for e in train)
    assert ds.attrs["config"]["action_noise"] == 0.05
    # observed joints lag the command by the servo only, unless the command was perturbed:
    # the perturbed demos leave their labels by more than the clean validation demo does
    lag = [np.abs(e.joint[1:, :7] - e.action[:-1, :7]).max() for e in train]
    val = ds.splits["val"][0]
    clean_lag = np.abs(val.joint[1:, :7] - val.action[:-1, :7]).max()
    assert min(lag) > clean_lag, (lag, clean_lag)
    again = collect(dataclasses_replace(cfg, out=tmp_path / "m.h5"), progress=False)
    assert array_checksum(path) == array_checksum(again)


def dataclasses_replace(cfg: CollectConfig, **kw) -> CollectConfig:
    import dataclasses

    return dataclasses.replace(cfg, **kw)
