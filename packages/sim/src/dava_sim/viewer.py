"""``dava-view``: look at a dataset — a contact-sheet PNG and an MP4/GIF of any episode.

Usage::

    dava-view data/tooluse.h5 --sheet reports/dataset/contact_sheet.png
    dava-view data/tooluse.h5 --episode train/ep_0024 --video ep24.mp4 --scale 4
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
from PIL import Image, ImageDraw

from .dataset import Dataset, DatasetError, Episode, read_dataset


def _upscale(frame: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour upscale of an (H, W, 3) uint8 frame, so 64x64 pixels stay visible."""
    return np.repeat(np.repeat(frame, scale, axis=0), scale, axis=1)


def find_episode(ds: Dataset, name: str) -> Episode:
    """``name`` as ``split/ep_NNNN`` (or ``split/N``)."""
    split, _, ep = name.partition("/")
    if split not in ds.splits:
        raise DatasetError(f"no split {split!r} in {ds.path}; splits: {list(ds.splits)}")
    episodes = ds.splits[split]
    key = f"/{split}/{ep}" if not ep.isdigit() else None
    for i, e in enumerate(episodes):
        if e.name == key or (ep.isdigit() and i == int(ep)):
            return e
    raise DatasetError(f"no episode {name!r} in {ds.path}; {split} has {len(episodes)} "
                       f"episodes, {episodes[0].name} .. {episodes[-1].name}")


def contact_sheet(ds: Dataset, per_row: int = 10, scale: int = 2,
                  episodes_per_motion: int = 1) -> np.ndarray:
    """One row per episode (the first ``episodes_per_motion`` of each motion in train),
    ``per_row`` frames evenly spaced in time, each labelled with its step and phase."""
    rows, labels = [], []
    seen: dict[str, int] = {}
    for ep in ds.splits.get("train", []):
        if seen.get(ep.motion, 0) >= episodes_per_motion:
            continue
        seen[ep.motion] = seen.get(ep.motion, 0) + 1
        steps = np.linspace(0, ep.length - 1, per_row).round().astype(int)
        rows.append([_upscale(ep.image[t], scale) for t in steps])
        labels.append([(ep.motion if i == 0 else "", int(t), ds.phase_names[ep.phase[t]])
                       for i, t in enumerate(steps)])
    if not rows:
        raise DatasetError(f"{ds.path} has no train episodes to show")
    h, w = rows[0][0].shape[:2]
    pad, text_h = 2, 12
    sheet = Image.new("RGB", (per_row * (w + pad) + pad, len(rows) * (h + text_h + pad) + pad),
                      (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for r, (frames, labs) in enumerate(zip(rows, labels, strict=True)):
        y = pad + r * (h + text_h + pad)
        for c, (frame, (motion, t, phase)) in enumerate(zip(frames, labs, strict=True)):
            x = pad + c * (w + pad)
            sheet.paste(Image.fromarray(frame), (x, y + text_h))
            draw.text((x, y), f"{motion} {t}:{phase}" if motion else f"{t}:{phase}",
                      fill=(0, 0, 0))
    return np.asarray(sheet)


def write_video(frames: np.ndarray, path: str | Path, fps: int = 10) -> Path:
    """(T, H, W, 3) uint8 -> MP4 (ffmpeg, H.264) or GIF, chosen by the suffix."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=round(1000 / fps), loop=0)
    elif path.suffix == ".mp4":
        # Sizes must be multiples of 16 for H.264 without resampling: 64 * scale is.
        imageio.mimsave(path, list(frames), fps=fps, macro_block_size=16)
    else:
        raise ValueError(f"video path {path} must end in .mp4 or .gif")
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dava-view", description=__doc__.split("\n")[0])
    p.add_argument("dataset", type=Path)
    p.add_argument("--sheet", type=Path, help="write a contact-sheet PNG here")
    p.add_argument("--episode", default="train/0", help="split/ep_NNNN or split/index")
    p.add_argument("--video", type=Path, help="write the episode as .mp4 or .gif here")
    p.add_argument("--scale", type=int, default=4, help="upscale factor of video frames")
    a = p.parse_args(argv)
    if not a.sheet and not a.video:
        p.error("nothing to do: give --sheet and/or --video")
    try:
        ds = read_dataset(a.dataset)
        if a.sheet:
            a.sheet.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(contact_sheet(ds)).save(a.sheet)
            print(f"dava-view: wrote {a.sheet}")
        if a.video:
            ep = find_episode(ds, a.episode)
            frames = np.stack([_upscale(f, a.scale) for f in ep.image])
            write_video(frames, a.video)
            print(f"dava-view: wrote {a.video} ({ep.name}, {ep.motion}, {ep.length} frames)")
    except (DatasetError, ValueError) as exc:
        print(f"dava-view: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
