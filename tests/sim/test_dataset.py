"""The HDF5 dataset contract: round trip, atomic writes, clear errors on bad files."""

from pathlib import Path

import h5py
import numpy as np
import pytest
from dava_sim.dataset import (
    SCHEMA_VERSION,
    DatasetError,
    Episode,
    array_checksum,
    read_attrs,
    read_dataset,
    write_dataset,
)

ATTRS = dict(
    mujoco_version="3.17.0", control_hz=10, physics_dt=0.002, image_height=8, image_width=8,
    camera={"fovy": 45.0}, config={"seed": 0}, seed=0, phase_names=["neutral", "reach"],
)


def make_episode(seed: int, t: int = 6) -> Episode:
    r = np.random.default_rng(seed)
    return Episode(
        motion="picking",
        image=r.integers(0, 256, (t, 8, 8, 3), dtype=np.uint8),
        joint=r.random((t, 8), dtype=np.float32),
        action=r.random((t, 8), dtype=np.float32),
        phase=r.integers(0, 2, t).astype(np.int8),
        privileged={"object": r.random((t, 3)), "object_uv": r.random((t, 2))},
        layout={"object_x": 0.5},
        seed=seed,
    )


def test_round_trip_preserves_arrays_and_attrs(tmp_path: Path) -> None:
    eps = [make_episode(0), make_episode(1)]
    path = write_dataset(tmp_path / "d.h5", ATTRS, {"train": eps, "val": [make_episode(2)]})
    ds = read_dataset(path)
    assert ds.attrs["schema_version"] == SCHEMA_VERSION
    assert ds.attrs["camera"] == {"fovy": 45.0}
    assert ds.phase_names == ["neutral", "reach"]
    assert [len(ds.splits[s]) for s in ("train", "val")] == [2, 1]
    for a, b in zip(eps, ds.splits["train"], strict=True):
        np.testing.assert_array_equal(a.image, b.image)
        np.testing.assert_array_equal(a.joint, b.joint)
        assert b.privileged["object"].dtype == np.float32
        assert b.layout == {"object_x": 0.5}


def test_checksum_depends_on_content_only(tmp_path: Path) -> None:
    a = write_dataset(tmp_path / "a.h5", ATTRS, {"train": [make_episode(0)]})
    b = write_dataset(tmp_path / "b.h5", ATTRS, {"train": [make_episode(0)]})
    c = write_dataset(tmp_path / "c.h5", ATTRS, {"train": [make_episode(1)]})
    assert array_checksum(a) == array_checksum(b) != array_checksum(c)


def test_failed_write_leaves_no_file(tmp_path: Path) -> None:
    def episodes():
        yield make_episode(0)
        raise RuntimeError("simulation diverged")

    with pytest.raises(RuntimeError):
        write_dataset(tmp_path / "d.h5", ATTRS, {"train": episodes()})
    assert list(tmp_path.iterdir()) == []


def test_inconsistent_episode_is_refused_before_writing(tmp_path: Path) -> None:
    bad = make_episode(0)
    bad.image = bad.image[:-1]
    with pytest.raises(DatasetError, match="steps"):
        write_dataset(tmp_path / "d.h5", ATTRS, {"train": [bad]})
    assert list(tmp_path.iterdir()) == []
    bad = make_episode(1)
    bad.action = bad.action[:-1]
    with pytest.raises(DatasetError, match="action"):
        write_dataset(tmp_path / "d.h5", ATTRS, {"train": [bad]})
    assert list(tmp_path.iterdir()) == []


def test_a_schema_1_file_is_refused_with_the_fix(tmp_path: Path) -> None:
    """Files from before ``action`` existed (labels = observed joints) must not train."""
    import h5py

    path = write_dataset(tmp_path / "d.h5", ATTRS, {"train": [make_episode(0)]})
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = 1
    with pytest.raises(DatasetError, match="schema version 1.*dava-collect"):
        read_dataset(path)


def test_missing_file_names_the_fix(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="dava-collect"):
        read_dataset(tmp_path / "nope.h5")


def test_truncated_file_is_a_clear_error(tmp_path: Path) -> None:
    path = write_dataset(tmp_path / "d.h5", ATTRS, {"train": [make_episode(0)]})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="corrupt or truncated|cannot be read"):
        read_dataset(path)


def test_other_schema_version_is_refused(tmp_path: Path) -> None:
    path = write_dataset(tmp_path / "d.h5", ATTRS, {"train": [make_episode(0)]})
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    with pytest.raises(DatasetError, match="schema version"):
        read_attrs(path)


def test_missing_key_is_named(tmp_path: Path) -> None:
    path = write_dataset(tmp_path / "d.h5", ATTRS, {"train": [make_episode(0)]})
    with h5py.File(path, "a") as f:
        del f["train/ep_0000/joint"]
    with pytest.raises(DatasetError, match=r"ep_0000.*joint"):
        read_dataset(path, splits=["train"])
