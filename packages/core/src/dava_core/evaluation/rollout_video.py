"""Rollout videos: larger head-camera renders with each attention head's heatmap laid faintly
over the scene and its point drawn and numbered in the head's own colour (head ``i`` = the
``head i`` of the Table II report), the trial's outcome written on the last frame, written as
H.264 MP4 at 10 fps.

A video of a trial with horizon ``T`` has ``T + 1`` frames: frame ``t < T`` is the scene the
policy saw at control step ``t`` with the points it attended to there (``info["coords"]``,
normalised (x = column, y = row) in [0, 1]; keypoints for FCN Attention, none for Vanilla FCN
or the expert) over their heatmaps (``info["heatmaps"]`` (N,h,w), each scaled to its own
maximum: where the head looks, not how sharply), and frame ``T`` is the final state with the
outcome.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v2 as iio
import numpy as np
from PIL import Image, ImageDraw, ImageFont

VIDEO_FPS = 10  # the control rate
VIDEO_SIZE = 256  # square render side [px]
# one colour per head (RGB), cycled beyond 8 heads
HEAD_COLOURS: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75), (60, 180, 75), (0, 130, 200), (255, 225, 25),
    (240, 50, 230), (70, 240, 240), (245, 130, 48), (145, 30, 180),
)
_SUCCESS_RGB = (40, 200, 60)
_FAIL_RGB = (230, 40, 40)


HEATMAP_ALPHA = 0.45  # opacity of a head's colour where its map peaks (faint elsewhere)


def head_colour(i: int) -> tuple[int, int, int]:
    return HEAD_COLOURS[i % len(HEAD_COLOURS)]


def overlay_heatmaps(frame: np.ndarray, heatmaps: np.ndarray | None,
                     alpha: float = HEATMAP_ALPHA) -> np.ndarray:
    """Tint ``frame`` (H,W,3) uint8 with each head's map ``heatmaps`` (N,h,w) (>= 0), upsampled
    bilinearly to the frame and scaled to its own maximum, in the head's colour; heads are laid
    on in order. None: the frame unchanged."""
    if heatmaps is None:
        return frame
    out = frame.astype(np.float32)
    h, w = frame.shape[:2]
    for i, m in enumerate(np.asarray(heatmaps, dtype=np.float32)):
        if not np.isfinite(m).all() or m.max() <= 0:
            continue
        up = np.asarray(Image.fromarray(m / m.max()).resize((w, h), Image.BILINEAR))
        a = (alpha * np.clip(up, 0.0, 1.0))[..., None]
        out = out * (1 - a) + np.asarray(head_colour(i), np.float32) * a
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def overlay_points(frame: np.ndarray, coords: np.ndarray | None, step: int | None = None,
                   radius: int = 5, heatmaps: np.ndarray | None = None) -> np.ndarray:
    """Draw attention points on ``frame`` (H,W,3) uint8; ``coords`` (N,2) in [0,1] or None;
    ``heatmaps`` (N,h,w) or None are laid under them first (:func:`overlay_heatmaps`).

    Head ``i`` gets ``HEAD_COLOURS[i % 8]``: a ring with a dark outline so it stays visible on
    both bright and dark surfaces, and its number beside it. ``step`` (if given) is written in
    the top-left corner. Returns a new uint8 array of the same shape.
    """
    img = Image.fromarray(np.ascontiguousarray(overlay_heatmaps(frame, heatmaps)))
    draw = ImageDraw.Draw(img)
    h, w = frame.shape[:2]
    if coords is not None:
        font = _font(max(9, h // 24))
        for i, (x, y) in enumerate(np.asarray(coords, dtype=float).reshape(-1, 2)):
            if not (np.isfinite(x) and np.isfinite(y)):
                continue
            cx, cy = x * (w - 1), y * (h - 1)
            box = (cx - radius, cy - radius, cx + radius, cy + radius)
            draw.ellipse(box, outline=(0, 0, 0), width=4)
            draw.ellipse(box, outline=head_colour(i), width=2)
            draw.text((cx + radius + 1, cy - radius - 2), str(i), fill=head_colour(i),
                      font=font, stroke_width=1, stroke_fill=(0, 0, 0))
    if step is not None:
        draw.text((4, 2), f"t={step}", fill=(255, 255, 255), font=_font(12))
    return np.asarray(img)


def outcome_banner(frame: np.ndarray, success: bool, reason: str | None) -> np.ndarray:
    """Write "SUCCESS" (green) or "FAIL: <reason>" (red) on a dark strip at the bottom."""
    img = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(img)
    h, w = frame.shape[:2]
    text = "SUCCESS" if success else f"FAIL: {reason or 'unknown'}"
    size = max(10, h // 16)
    strip = int(size * 1.8)
    draw.rectangle((0, h - strip, w, h), fill=(0, 0, 0))
    draw.text((6, h - strip + (strip - size) // 2 - 1), text,
              fill=_SUCCESS_RGB if success else _FAIL_RGB, font=_font(size))
    return np.asarray(img)


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: fixed-size bitmap font
        return ImageFont.load_default()


def write_mp4(path: str | Path, frames: list[np.ndarray], fps: int = VIDEO_FPS) -> Path:
    """Write ``frames`` (each (H,W,3) uint8, H and W multiples of 16) as H.264 MP4."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = iio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=16,
                            ffmpeg_log_level="error")
    try:
        for f in frames:
            writer.append_data(f)
    finally:
        writer.close()
    return path


class TrialVideo:
    """Frames of one trial, collected step by step and written with its outcome at the end."""

    def __init__(self, path: str | Path, size: int = VIDEO_SIZE) -> None:
        if size % 16:
            raise ValueError(f"video size {size}: use a multiple of 16 (H.264 macro blocks)")
        self.path = Path(path)
        self.size = size
        self.frames: list[np.ndarray] = []

    def add(self, render: np.ndarray, coords: np.ndarray | None,
            heatmaps: np.ndarray | None = None) -> None:
        """Add the frame of the current control step; ``render`` (size,size,3) uint8, the
        heads' ``coords`` (N,2) and ``heatmaps`` (N,h,w) (either may be None)."""
        self.frames.append(overlay_points(render, coords, step=len(self.frames),
                                          heatmaps=heatmaps))

    def finish(self, render: np.ndarray, success: bool, reason: str | None) -> Path:
        """Add the final frame with the outcome banner and write the MP4."""
        self.frames.append(outcome_banner(render, success, reason))
        out = write_mp4(self.path, self.frames)
        self.frames = []
        return out
