"""Object-level accuracy, automated (the paper judged by hand whether the robot handled the right object).

From a video alone plus what the dataset records (every candidate object's name and initial position, the target
object and its destination, the camera's world-to-pixel matrix), the judge decides which object the video moved:

1. project every cube's initial 3D position into the (upright, resized) first frame and read its reference colour
   there (the first frame is the conditioning image, identical in generated and true videos);
2. in every frame, find each cube by colour (pixels within ``COLOUR_TOLERANCE`` of its reference, nearest cube's
   colour wins), and track its centroid;
3. the moved object is the cube whose centroid ends farthest from where it started, if that is more than
   ``MOTION_PIXELS``; otherwise nothing moved. The verdict is *correct* when the moved cube is the target, and
   *placed* when, in addition, it ends within ``PLACE_PIXELS`` of the destination's projection.

The judge is itself measured: run on the ground-truth videos it should call (nearly) all of them correct; that
rate is reported beside every accuracy it produces. Conventions: videos ``(F, H, W, 3) uint8`` upright; pixel
coordinates ``(u, v)`` = (column, row); distances in pixels of the video; the ``world_to_pixel`` matrix maps to an
image of ``camera_size`` pixels and is rescaled to the video's size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Sequence

import numpy as np

COLOUR_TOLERANCE = 60.0  # RGB distance to a cube's reference colour
MIN_PIXELS = 2  # fewer matching pixels: the cube is not visible in that frame
MOTION_FRACTION = 0.06  # of the image width: less is "no motion"
PLACE_FRACTION = 0.12


@dataclass
class Verdict:
    moved: Optional[str]  # name of the moved cube, or None
    correct: bool  # moved == target
    placed: bool  # correct and ends at the destination
    displacement: Dict[str, float]  # pixels, per cube


def project(world_to_pixel: np.ndarray, points: np.ndarray, camera_size: Sequence[int],
            image_size: Sequence[int]) -> np.ndarray:
    """World points ``(..., 3)`` -> pixel ``(..., 2)`` (u, v) in an image of ``image_size`` (H, W), from a camera
    matrix calibrated for ``camera_size`` (H, W)."""
    homogeneous = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1)
    uvw = homogeneous @ np.asarray(world_to_pixel, np.float64).T
    uv = uvw[..., :2] / uvw[..., 2:3]
    return uv * np.array([image_size[1] / camera_size[1], image_size[0] / camera_size[0]])


def reference_colours(frame: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Median colour ``(O, 3)`` of the 3x3 patch at each pixel ``(O, 2)`` of ``frame``."""
    h, w = frame.shape[:2]
    out = []
    for u, v in np.round(pixels).astype(int):
        u, v = np.clip(u, 1, w - 2), np.clip(v, 1, h - 2)
        out.append(np.median(frame[v - 1:v + 2, u - 1:u + 2].reshape(-1, 3).astype(np.float64), axis=0))
    return np.array(out)


def track(video: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """Centroids ``(F, O, 2)`` (u, v) of each colour's pixels per frame; NaN where fewer than ``MIN_PIXELS``."""
    f, h, w = video.shape[:3]
    dist = np.linalg.norm(video[:, :, :, None, :].astype(np.float64) - colours[None, None, None], axis=-1)
    nearest = dist.argmin(axis=-1)
    close = dist.min(axis=-1) < COLOUR_TOLERANCE
    vs, us = np.mgrid[0:h, 0:w]
    out = np.full((f, len(colours), 2), np.nan)
    for o in range(len(colours)):
        mask = close & (nearest == o)
        count = mask.sum(axis=(1, 2))
        ok = count >= MIN_PIXELS
        out[ok, o, 0] = (mask * us).sum(axis=(1, 2))[ok] / count[ok]
        out[ok, o, 1] = (mask * vs).sum(axis=(1, 2))[ok] / count[ok]
    return out


def judge(video: np.ndarray, cubes: Sequence[str], start_pixels: np.ndarray, target: str,
          dest_pixel: np.ndarray) -> Verdict:
    """Which cube ``video`` moved; ``start_pixels (O, 2)`` are the cubes' initial projections (same order as
    ``cubes``), ``dest_pixel (2,)`` the destination's."""
    colours = reference_colours(video[0], start_pixels)
    tracks = track(video, colours)
    width = video.shape[2]
    displacement = {}
    end = {}
    for o, name in enumerate(cubes):
        seen = np.flatnonzero(~np.isnan(tracks[:, o, 0]))
        if len(seen) == 0:
            displacement[name] = 0.0
            continue
        last = tracks[seen[-1], o]
        end[name] = last
        displacement[name] = float(np.linalg.norm(last - start_pixels[o]))
    moved = max(displacement, key=displacement.get)
    if displacement[moved] < MOTION_FRACTION * width:
        moved = None
    correct = moved == target
    placed = bool(correct and np.linalg.norm(end[moved] - dest_pixel) < PLACE_FRACTION * width)
    return Verdict(moved, bool(correct), placed, displacement)
