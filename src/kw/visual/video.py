"""Videos a person can play: H.264 MP4 (yuv420p, what browsers and editors play) through imageio-ffmpeg's bundled
ffmpeg, animated GIFs (Pillow) for pages that cannot embed a video, and side-by-side panels with a label over each
and the key-frame positions marked on a timeline under them.

Conventions: videos ``(F, H, W, 3) uint8`` RGB, upright; frame ``f`` of ``F`` is shown at ``f / fps`` seconds.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional, Sequence

import cv2
import numpy as np

from kw.io import atomic_path

LABEL_HEIGHT = 16  # pixels of the caption band over each panel
TIMELINE_HEIGHT = 10  # pixels of the key-frame timeline over each panel


H264_CRF = 25  # x264's constant rate factor: imageio-ffmpeg's default quality (5 of 10)


def write_h264(path: str | Path, frames: np.ndarray, fps: float) -> None:
    """``frames (F, H, W, 3) uint8`` RGB -> an H.264 MP4 at ``fps`` (written to a temporary name, then renamed).
    H and W are padded to even numbers with black (yuv420p needs them even). ffmpeg's exit status is checked:
    a full disk or a file-size limit is an ``OSError`` (ENOSPC / EFBIG) naming ``path``, and nothing is renamed
    into place (imageio-ffmpeg's writer ignores the status and would leave a truncated video)."""
    import errno
    import signal
    import subprocess
    from fractions import Fraction

    import imageio_ffmpeg

    frames = np.ascontiguousarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"{path}: frames must be (F, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    h, w = frames.shape[1:3]
    frames = np.ascontiguousarray(np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0))))
    rate = str(Fraction(fps).limit_denominator())
    with atomic_path(path) as tmp:
        cmd = [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-y",
            "-v",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            f"{frames.shape[2]}x{frames.shape[1]}",
            "-r",
            rate,
            "-i",
            "-",
            "-an",
            "-vcodec",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-crf",
            str(H264_CRF),
            "-f",
            "mp4",
            "-movflags",
            "+faststart",
            str(tmp),
        ]
        done = subprocess.run(cmd, input=frames.tobytes(), capture_output=True)
        if done.returncode == -signal.SIGXFSZ:  # killed at the file-size limit (ulimit -f)
            raise OSError(errno.EFBIG, os.strerror(errno.EFBIG), str(path))
        if done.returncode:
            said = done.stderr.decode("utf-8", "replace")
            for code, words in (
                (errno.ENOSPC, "No space left"),
                (errno.EFBIG, "File too large"),
                (errno.EDQUOT, "Disk quota"),
            ):
                if words in said:
                    raise OSError(code, os.strerror(code), str(path))
            last = next((line for line in reversed(said.splitlines()) if line.strip()), "")
            raise RuntimeError(f"{path}: ffmpeg exited with status {done.returncode}: {last.strip()[:300]}")


def write_gif(path: str | Path, frames: np.ndarray, fps: float) -> None:
    """``frames (F, H, W, 3) uint8`` RGB -> an endlessly looping animated GIF at ``fps`` (Pillow; one adaptive
    palette of 255 colours for the whole clip, so flat regions do not flicker; written to a temporary name). GIF
    delays are whole centiseconds, so 16 fps plays at 1/0.06 s."""
    from PIL import Image

    frames = np.ascontiguousarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"{path}: frames must be (F, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    palette = Image.fromarray(frames.reshape(-1, frames.shape[2], 3)[:: max(1, len(frames) // 8)]).quantize(255)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    with atomic_path(path) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            loop=0,
            duration=int(round(1000 / fps)),
            optimize=False,
        )


def labelled_panels(
    videos: Sequence[np.ndarray],
    labels: Sequence[str],
    scale: int = 2,
    keyframes: Optional[Sequence[Optional[Sequence[int]]]] = None,
) -> np.ndarray:
    """Side by side ``videos`` (each ``(F, H, W, 3) uint8``), each enlarged ``scale`` times (nearest) under its
    label. ``keyframes``: one list of frame indices per panel (or None for a panel without); each panel then has a
    timeline of its own between its label and its frames (above the frames, where a player's controls do not cover
    it), its key frames as red ticks and the frame on screen as a black cursor.
    Returns ``(F, LABEL_HEIGHT [+ TIMELINE_HEIGHT] + H * scale, len(videos) * W * scale, 3) uint8``."""
    if len(videos) != len(labels):
        raise ValueError(f"{len(videos)} videos and {len(labels)} labels")
    if keyframes is not None and len(keyframes) != len(videos):
        raise ValueError(f"{len(videos)} videos and {len(keyframes)} key-frame lists")
    f, h, w = videos[0].shape[:3]
    if any(v.shape != videos[0].shape for v in videos):
        raise ValueError(f"videos differ in shape: {[v.shape for v in videos]}")
    panel_w = w * scale
    strip = np.concatenate([np.repeat(np.repeat(v, scale, axis=1), scale, axis=2) for v in videos], axis=2)
    font, bands = cv2.FONT_HERSHEY_SIMPLEX, []
    for label in labels:  # each on its own band: shrunk to fit its panel (down to legible), else clipped there
        tile = np.full((LABEL_HEIGHT, panel_w, 3), 255, np.uint8)
        size = max(0.3, 0.4 * min(1.0, (panel_w - 6) / max(cv2.getTextSize(label, font, 0.4, 1)[0][0], 1)))
        cv2.putText(tile, label, (3, LABEL_HEIGHT - 4), font, size, (0, 0, 0), 1, cv2.LINE_AA)
        bands.append(tile)
    band = np.concatenate(bands, axis=1)
    out = np.concatenate([np.broadcast_to(band, (f, *band.shape)), strip], axis=1)
    if keyframes is None:
        return np.ascontiguousarray(out)
    lines = np.concatenate([timeline(f, panel_w, k) for k in keyframes], axis=2)
    return np.concatenate([out[:, :LABEL_HEIGHT], lines, out[:, LABEL_HEIGHT:]], axis=1)


def timeline(frames: int, width: int, keyframes: Optional[Sequence[int]]) -> np.ndarray:
    """``(frames, TIMELINE_HEIGHT, width, 3) uint8``: key frames as red ticks in the lower half (none if
    ``keyframes`` is None), the frame on screen as a black cursor in the upper half, a light margin at each end."""
    x = lambda i: 2 + int(round(i * (width - 5) / max(frames - 1, 1)))  # noqa: E731
    line = np.full((TIMELINE_HEIGHT, width, 3), 235, np.uint8)
    line[:, :1] = line[:, -1:] = 255  # a white seam between panels
    for k in keyframes if keyframes is not None else ():
        line[TIMELINE_HEIGHT // 2 : -1, x(k) - 1 : x(k) + 1] = (200, 40, 40)
    out = np.repeat(line[None], frames, axis=0)
    for i in range(frames):
        out[i, 1 : TIMELINE_HEIGHT // 2, x(i) - 1 : x(i) + 1] = (0, 0, 0)
    return out
