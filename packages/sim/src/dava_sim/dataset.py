"""The HDF5 demonstration dataset: schema, atomic writer and validating reader.

Layout of a file (schema version :data:`SCHEMA_VERSION`)::

    /                       attrs: schema_version, mujoco_version, control_hz, physics_dt,
                                   image_height, image_width, camera (JSON), config (JSON),
                                   seed, phase_names (JSON list), joint_names (JSON list)
    /<split>/<episode>      one group per episode, split in {"train", "val"}, episode "ep_0000"...
        image               uint8   (T, H, W, 3)   RGB head-camera frames
        joint               float32 (T, J)         observed: 7 arm angles [rad] + gripper
                                                   opening [m]
        action              float32 (T, J)         the command applied after frame t (the position
                                                   servos' target; the last one repeats): what
                                                   the models learn
        phase               int8    (T,)           index into phase_names
        privileged/<key>    float32 (T, 3)         world positions [m] (analysis only)
        privileged/<key>_uv float32 (T, 2)         normalised image coords (x=col, y=row) in [0, 1]
        attrs: motion (str), layout (JSON), seed (int), success (bool), length (int)

Readers never trust a file: :func:`read_dataset` checks the schema version and every key
and raises :class:`DatasetError` naming the file, the item and the fix.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

# 2: episodes carry ``action`` (the expert's commands). Version 1 files (labels = observed
# joints, which a robot cannot execute: see docs/task.md) are refused.
SCHEMA_VERSION = 2
SPLITS = ("train", "val")
PRIVILEGED_KEYS = ("gripper_tip", "tool_blade", "tool_handle", "object")
REQUIRED_ROOT_ATTRS = (
    "schema_version",
    "mujoco_version",
    "control_hz",
    "physics_dt",
    "image_height",
    "image_width",
    "camera",
    "config",
    "seed",
    "phase_names",
)


class DatasetError(ValueError):
    """A dataset file is missing, corrupt, truncated or of another schema."""


@dataclass
class Episode:
    """One demonstration. T steps, J joints, images H x W."""

    motion: str
    image: np.ndarray  # uint8 (T, H, W, 3)
    joint: np.ndarray  # float32 (T, J) observed
    action: np.ndarray  # float32 (T, J) command applied after frame t
    phase: np.ndarray  # int8 (T,)
    privileged: dict[str, np.ndarray]  # key -> (T, 3) world [m]; key_uv -> (T, 2) in [0, 1]
    layout: dict[str, Any]
    seed: int
    success: bool = True
    name: str = ""

    @property
    def length(self) -> int:
        return int(self.joint.shape[0])

    def validate(self) -> None:
        """Raise DatasetError if the arrays disagree in length, dtype or shape."""
        t = self.length
        if self.image.dtype != np.uint8 or self.image.ndim != 4 or self.image.shape[-1] != 3:
            raise DatasetError(f"episode {self.name!r}: image must be uint8 (T,H,W,3), "
                               f"got {self.image.dtype} {self.image.shape}")
        if self.joint.ndim != 2:
            raise DatasetError(
                f"episode {self.name!r}: joint must be (T,J), got {self.joint.shape}"
            )
        if self.action.shape != self.joint.shape:
            raise DatasetError(f"episode {self.name!r}: action must be (T,J) like joint "
                               f"{self.joint.shape}, got {self.action.shape}")
        for key, arr in [("image", self.image), ("phase", self.phase)] + list(
            self.privileged.items()
        ):
            if arr.shape[0] != t:
                raise DatasetError(
                    f"episode {self.name!r}: {key} has {arr.shape[0]} steps, joint has {t}"
                )


@dataclass
class Dataset:
    """A whole file in memory: root attributes and episodes per split."""

    attrs: dict[str, Any]
    splits: dict[str, list[Episode]] = field(default_factory=dict)
    path: Path | None = None

    @property
    def phase_names(self) -> list[str]:
        return list(self.attrs["phase_names"])

    @property
    def image_size(self) -> tuple[int, int]:
        return int(self.attrs["image_height"]), int(self.attrs["image_width"])

    @property
    def joint_dim(self) -> int:
        eps = next(iter(e for s in self.splits.values() for e in s), None)
        if eps is None:
            raise DatasetError(f"{self.path}: the dataset holds no episodes")
        return int(eps.joint.shape[1])


def _json_attr(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


def write_dataset(
    path: str | os.PathLike[str],
    attrs: dict[str, Any],
    splits: dict[str, Iterable[Episode]],
    compression: str | None = "gzip",
) -> Path:
    """Write episodes to ``path`` atomically: a temporary file beside it, renamed at the end.

    ``splits`` may hold generators: episodes are written as they arrive, so a failure part-way
    (an exception, Ctrl-C) removes the temporary file and leaves no partial dataset behind.
    JSON-valued attributes (camera, config, phase_names, joint_names) are serialised here.
    """
    path = Path(path)
    unknown = set(splits) - set(SPLITS)
    if unknown:
        raise DatasetError(f"unknown split(s) {sorted(unknown)}; valid: {list(SPLITS)}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            root = {"schema_version": SCHEMA_VERSION, **attrs}
            for key, value in root.items():
                if isinstance(value, dict | list | tuple):
                    value = _json_attr(value)
                f.attrs[key] = value
            for split, episodes in splits.items():
                group = f.create_group(split, track_order=True)
                for i, ep in enumerate(episodes):
                    ep.validate()
                    _write_episode(group.create_group(f"ep_{i:04d}"), ep, compression)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _write_episode(g: h5py.Group, ep: Episode, compression: str | None) -> None:
    # Fixed chunking and no timestamps keep files from one seed byte-identical in their arrays.
    g.create_dataset("image", data=ep.image, compression=compression,
                     chunks=(1, *ep.image.shape[1:]))
    g.create_dataset("joint", data=ep.joint.astype(np.float32))
    g.create_dataset("action", data=ep.action.astype(np.float32))
    g.create_dataset("phase", data=ep.phase.astype(np.int8))
    priv = g.create_group("privileged", track_order=True)
    for key, arr in ep.privileged.items():
        priv.create_dataset(key, data=np.asarray(arr, dtype=np.float32))
    g.attrs["motion"] = ep.motion
    g.attrs["layout"] = _json_attr(ep.layout)
    g.attrs["seed"] = int(ep.seed)
    g.attrs["success"] = bool(ep.success)
    g.attrs["length"] = ep.length


def _decode_attr(value: Any) -> Any:
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str) and value[:1] in "[{":
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_attrs(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Root attributes only (cheap): checks the file opens and has the current schema."""
    path = Path(path)
    with _open(path) as f:
        return _check_root(path, f)


def _open(path: Path) -> h5py.File:
    if not path.exists():
        raise DatasetError(f"dataset {path} does not exist; create it with `dava-collect`")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(
            f"dataset {path} is corrupt or truncated ({exc}); delete it and re-run `dava-collect`"
        ) from exc


def _check_root(path: Path, f: h5py.File) -> dict[str, Any]:
    attrs = {k: _decode_attr(v) for k, v in f.attrs.items()}
    version = attrs.get("schema_version")
    if version != SCHEMA_VERSION:
        raise DatasetError(
            f"dataset {path} has schema version {version!r}, this code reads "
            f"{SCHEMA_VERSION}; re-create it with `dava-collect`"
        )
    missing = [k for k in REQUIRED_ROOT_ATTRS if k not in attrs]
    if missing:
        raise DatasetError(
            f"dataset {path} lacks root attribute(s) {missing}; re-run `dava-collect`"
        )
    return attrs


def read_dataset(
    path: str | os.PathLike[str], splits: Iterable[str] = SPLITS
) -> Dataset:
    """Load the whole file into memory, validating schema, keys, dtypes and lengths."""
    path = Path(path)
    with _open(path) as f:
        attrs = _check_root(path, f)
        ds = Dataset(attrs=attrs, path=path)
        for split in splits:
            if split not in f:
                raise DatasetError(f"dataset {path} has no split {split!r}; found {list(f)}")
            ds.splits[split] = list(_read_split(path, f[split]))
    return ds


def _read_split(path: Path, group: h5py.Group) -> Iterator[Episode]:
    for name, g in group.items():
        where = f"dataset {path}, episode {group.name}/{name}"
        try:
            missing = [k for k in ("image", "joint", "action", "phase", "privileged")
                       if k not in g]
            if missing:
                raise DatasetError(f"{where} lacks {missing}; re-run `dava-collect`")
            ep_attrs = {k: _decode_attr(v) for k, v in g.attrs.items()}
            for key in ("motion", "layout", "seed"):
                if key not in ep_attrs:
                    raise DatasetError(f"{where} lacks attribute {key!r}; re-run `dava-collect`")
            ep = Episode(
                motion=str(ep_attrs["motion"]),
                image=g["image"][()],
                joint=g["joint"][()],
                action=g["action"][()],
                phase=g["phase"][()],
                privileged={k: v[()] for k, v in g["privileged"].items()},
                layout=ep_attrs["layout"],
                seed=int(ep_attrs["seed"]),
                success=bool(ep_attrs.get("success", True)),
                name=f"{group.name}/{name}",
            )
        except (OSError, KeyError) as exc:
            raise DatasetError(
                f"{where} cannot be read ({exc}); the file is corrupt, re-run `dava-collect`"
            ) from exc
        ep.validate()
        yield ep


def array_checksum(path: str | os.PathLike[str]) -> str:
    """SHA-256 over every array and attribute in a fixed order: equal for equal content,
    independent of HDF5's container bytes (which differ between writes)."""
    h = hashlib.sha256()
    with _open(Path(path)) as f:

        def visit(name: str, obj: h5py.HLObject) -> None:
            h.update(name.encode())
            for k in sorted(obj.attrs):
                h.update(k.encode())
                h.update(repr(_decode_attr(obj.attrs[k])).encode())
            if isinstance(obj, h5py.Dataset):
                h.update(np.ascontiguousarray(obj[()]).tobytes())

        visit("/", f)
        f.visititems(visit)
    return h.hexdigest()
