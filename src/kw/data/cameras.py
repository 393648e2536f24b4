"""Camera and image-orientation conventions, in one place.

- Images are ``(T, H, W, 3) uint8`` RGB. *Upright* means row 0 is the top of the scene. LIBERO stores its renders
  rotated by 180 degrees; :func:`upright` turns them upright (and, being an involution for ``rot180``, turns an
  upright render into LIBERO's storage orientation).
- Pixels are ``(u, v)`` = (column, row) of the upright image, float, origin at the top-left pixel corner.
- A camera record (what ``data/raw`` files keep per camera in ``data.attrs["cameras"]``) holds ``K`` (3x3
  intrinsics), ``world_to_pixel`` (3x4: homogeneous world point in metres -> homogeneous upright pixel), optionally
  ``camera_to_world`` (4x4, OpenCV axes: x right, y down, z forward), and ``moving`` (a wrist camera: its
  extrinsics are those at reset).
"""

from __future__ import annotations

from typing import Optional, Sequence

import cv2
import numpy as np

FLIP_CODES = {"rot180": -1, "vflip": 0}  # cv2.flip codes


def upright(frames: np.ndarray, mode: str = "rot180") -> np.ndarray:
    """Turn stored (upside-down) LIBERO frames upright. ``frames`` (T, H, W, C); returns a contiguous copy.

    ``rot180`` rotates by 180 degrees (what WorldVLA and OpenVLA do), ``vflip`` mirrors rows only, ``none`` keeps.
    """
    if mode == "none":
        return frames.copy()
    if mode not in FLIP_CODES:
        raise ValueError(f"flip mode {mode!r}: expected rot180, vflip or none")
    out = np.empty_like(frames)
    for i in range(len(frames)):  # cv2.flip per frame: ~2x faster than copying a negatively strided view
        cv2.flip(frames[i], FLIP_CODES[mode], dst=out[i])
    return out


def camera_record(
    K: np.ndarray, world_to_pixel: np.ndarray, moving: bool, camera_to_world: Optional[np.ndarray] = None
) -> dict:
    """The JSON-ready record of one camera (see the module docstring)."""
    record = {"K": np.asarray(K, np.float64).tolist()}
    if camera_to_world is not None:
        record["camera_to_world"] = np.asarray(camera_to_world, np.float64).tolist()
    record["world_to_pixel"] = np.asarray(world_to_pixel, np.float64).tolist()
    record["moving"] = bool(moving)
    return record


def project(
    world_to_pixel: np.ndarray,
    points: np.ndarray,
    camera_size: Optional[Sequence[int]] = None,
    image_size: Optional[Sequence[int]] = None,
) -> np.ndarray:
    """World points ``(..., 3)`` metres -> upright pixel coordinates ``(..., 2)`` float (u, v).

    ``world_to_pixel`` is calibrated for images of ``camera_size`` (H, W); with ``image_size`` (H, W) given too,
    the pixels are rescaled to an image of that size (e.g. a prepared 64x64 frame of a 128x128 render)."""
    points = np.asarray(points, np.float64)
    homogeneous = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1)
    uvw = homogeneous @ np.asarray(world_to_pixel, np.float64).T
    uv = uvw[..., :2] / uvw[..., 2:3]
    if image_size is None:
        return uv
    return uv * np.array([image_size[1] / camera_size[1], image_size[0] / camera_size[0]])
