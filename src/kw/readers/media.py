"""Decoding stored images and videos into frames (the LeRobot reader's image features).

Conventions: frames are ``(N, H, W, 3) uint8`` RGB in the orientation they were stored in; times are seconds
from the start of the video file; errors are :class:`kw.readers.libero.RawFormatError` subclasses naming the file,
episode and feature (``error(path, problem)`` is supplied by the caller).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, List, Optional, Sequence

import cv2
import numpy as np

# LeRobot's own default (lerobot.datasets.video_utils: tolerance_s): a requested time must match a frame's
# presentation time this closely, or the dataset's timestamps and its video disagree.
TIME_TOLERANCE_S = 1e-4
SEEK_MARGIN_S = 1.0  # seek this far before the first time: a keyframe at or before it, whatever the pts rounding

ErrorFactory = Callable[[Path, str], Exception]


def decode_video_frames(
    path: Path, times: np.ndarray, error: ErrorFactory, tolerance: float = TIME_TOLERANCE_S
) -> np.ndarray:
    """The frames of the mp4 at ``path`` nearest to ``times (N,)`` seconds (sorted) -> ``(N, H, W, 3) uint8``.

    Decodes forward from the keyframe before the first time (PyAV: any codec its FFmpeg decodes, AV1 through
    dav1d, H.264, ...) and takes, per time, the nearest decoded frame; a nearest frame further than ``tolerance``
    away is an error, as in LeRobot's decoder. ``N = 0`` returns ``(0, 0, 0, 3)``."""
    import av

    times = np.asarray(times, np.float64)
    if len(times) == 0:
        return np.zeros((0, 0, 0, 3), np.uint8)
    if not path.is_file():
        raise error(path, "video file not found")
    best: List[Optional[np.ndarray]] = [None] * len(times)
    gap = np.full(len(times), np.inf)  # |frame time - requested time| of the best frame so far
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise error(path, "no video stream")
            stream = container.streams.video[0]
            container.seek(
                max(int((times[0] - SEEK_MARGIN_S) / stream.time_base), 0),
                stream=stream,
                backward=True,
                any_frame=False,
            )
            for frame in container.decode(stream):
                if frame.pts is None:
                    raise error(path, "a frame without a presentation time")
                t = float(frame.pts * stream.time_base)
                near = np.abs(times - t)
                better = near < gap
                if better.any():
                    image = frame.to_ndarray(format="rgb24")
                    for i in np.flatnonzero(better):
                        best[i], gap[i] = image, near[i]
                if t > times[-1] + tolerance:
                    break
    except av.error.FFmpegError as err:
        raise error(path, f"undecodable video ({err})") from None
    off = np.flatnonzero(gap > tolerance)
    if len(off):
        i = off[0]
        found = "no frame at all" if best[i] is None else f"the nearest frame is {gap[i]:.4f} s away"
        raise error(
            path,
            f"no frame at {times[i]:.4f} s ({found}; {len(off)} of {len(times)} requested times "
            f"off by more than {tolerance} s)",
        )
    return np.stack(best)


def decode_images(encoded: Sequence[Optional[bytes]], error: Callable[[str], Exception]) -> np.ndarray:
    """PNG/JPEG bytes per frame -> ``(N, H, W, 3) uint8`` RGB; ``error(problem)`` builds the exception."""
    frames = []
    for i, data in enumerate(encoded):
        if not data:
            raise error(f"frame {i}: no image bytes (images stored by path are not supported)")
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise error(f"frame {i}: undecodable image bytes")
        frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    if len({f.shape for f in frames}) > 1:
        raise error("images of different sizes in one episode")
    return np.stack(frames) if frames else np.zeros((0, 0, 0, 3), np.uint8)
