"""Pure per-episode transforms used by the prepare stage.

Conventions: steps and frames are indexed from 0 in recording order; ``actions`` are ``(T, 7)`` (6 motion
dims, then the gripper command); images are ``(T, H, W, 3) uint8`` RGB with row 0 at the top once upright.
"""

from __future__ import annotations

import cv2
import numpy as np


def noop_keep_mask(actions: np.ndarray, threshold: float = 1e-4) -> np.ndarray:
    """Steps to keep after dropping no-ops, as in OpenVLA/WorldVLA's LIBERO regeneration.

    A step is a no-op when ``||action[:6]|| < threshold`` and its gripper command equals that of the previous
    *kept* step; before the first kept step every motionless step is a no-op. Because a dropped step always
    repeats the previous kept step's gripper command, "previous kept step" can be replaced by "previous step",
    which makes the rule vectorisable.

    Args:
        actions: ``(T, 7)`` float.
    Returns:
        ``(T,)`` bool, True where the step is kept.
    """
    actions = np.asarray(actions)
    if actions.ndim != 2 or actions.shape[1] < 2:
        raise ValueError(f"actions must be (T, 7), got {actions.shape}")
    moving = np.linalg.norm(actions[:, :-1], axis=1) >= threshold
    if not moving.any():
        return np.zeros(len(actions), dtype=bool)
    first = int(np.argmax(moving))
    gripper = actions[:, -1]
    changed = np.zeros(len(actions), dtype=bool)
    changed[1:] = gripper[1:] != gripper[:-1]
    keep = moving | changed
    keep[:first] = False
    return keep


def resize_frames(frames: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize ``(T, H, W, 3) uint8`` frames to ``(T, height, width, 3)``: area averaging when shrinking
    (no aliasing), bicubic when enlarging."""
    t, h, w = frames.shape[:3]
    if (h, w) == (height, width):
        return frames.copy()
    interp = cv2.INTER_AREA if height <= h and width <= w else cv2.INTER_CUBIC
    out = np.empty((t, height, width, frames.shape[3]), dtype=frames.dtype)
    for i in range(t):
        out[i] = cv2.resize(frames[i], (width, height), interpolation=interp)
    return out


def resample_indices(num_steps: int, num_frames: int) -> np.ndarray:
    """``num_frames`` step indices spread uniformly over ``[0, num_steps - 1]``, both ends included.

    Index ``j`` is ``round(j * (num_steps - 1) / (num_frames - 1))`` rounding halves up. With
    ``num_steps >= num_frames`` the indices are strictly increasing (no frame repeats).

    Returns:
        ``(num_frames,)`` int64.
    """
    if num_frames < 2:
        raise ValueError(f"num_frames must be >= 2, got {num_frames}")
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    j = np.arange(num_frames, dtype=np.int64)
    # Integer arithmetic: floor((2 j (T-1) + (F-1)) / (2 (F-1))) == round-half-up of j (T-1) / (F-1), exactly.
    return (2 * j * (num_steps - 1) + (num_frames - 1)) // (2 * (num_frames - 1))
