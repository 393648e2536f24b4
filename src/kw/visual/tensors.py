"""Frames between their stored form and the models' tensors.

Conventions: stored frames ``(..., H, W, 3) uint8`` upright (row 0 at the top); model tensors ``(..., 3, H, W)``
float in [-1, 1] (what every model of the pipeline reads and writes). Conversions are exact inverses on uint8 input
(``to_uint8(to_model(x)) == x``).
"""

from __future__ import annotations

import numpy as np
import torch


def to_model(frames: np.ndarray) -> torch.Tensor:
    """``(..., H, W, 3) uint8`` -> ``(..., 3, H, W) float32`` in [-1, 1]."""
    t = torch.from_numpy(np.ascontiguousarray(frames)).float().div(127.5).sub(1.0)
    return t.movedim(-1, -3)


def to_uint8(images: torch.Tensor) -> np.ndarray:
    """``(..., 3, H, W)`` in [-1, 1] -> ``(..., H, W, 3) uint8`` (rounded, clipped)."""
    x = images.detach().float().clamp(-1, 1).add(1).mul(127.5).round().to(torch.uint8)
    return x.movedim(-3, -1).cpu().numpy()
