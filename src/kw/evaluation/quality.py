"""Video quality against ground truth (paper section 4): PSNR and SSIM, per frame, on uint8 RGB frames.

Conventions: videos ``(F, H, W, 3) uint8``; PSNR in dB with peak 255 on all channels together (identical frames
give +inf, which :func:`video_psnr` caps at ``PSNR_CAP`` so averages stay finite); SSIM as Wang et al. (2004) with
an 11x11 Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03, computed per channel on the valid region and averaged,
as ``skimage.metrics.structural_similarity(..., gaussian_weights=True, channel_axis=-1)`` does.
"""

from __future__ import annotations

import cv2
import numpy as np

PSNR_CAP = 100.0


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    """PSNR (dB) between two uint8 images or videos of the same shape."""
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def _gaussian_filter(x: np.ndarray) -> np.ndarray:
    # 11 taps, sigma 1.5, valid region only (crop 5 pixels on each side afterwards)
    return cv2.GaussianBlur(x, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)[5:-5, 5:-5]


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM between two ``(H, W, 3)`` uint8 images (H, W >= 11)."""
    if min(a.shape[:2]) < 11:
        raise ValueError(f"SSIM needs images of at least 11x11 pixels, got {a.shape[:2]}")
    x, y = a.astype(np.float64), b.astype(np.float64)
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    n = 121  # sample covariance, as skimage (use_sample_covariance=True)
    mx, my = _gaussian_filter(x), _gaussian_filter(y)
    vx = (_gaussian_filter(x * x) - mx * mx) * n / (n - 1)
    vy = (_gaussian_filter(y * y) - my * my) * n / (n - 1)
    cxy = (_gaussian_filter(x * y) - mx * my) * n / (n - 1)
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    return float(s.mean())


def video_psnr(pred: np.ndarray, truth: np.ndarray) -> float:
    """Mean over frames of per-frame PSNR (each capped at ``PSNR_CAP``)."""
    _same_shape(pred, truth)
    return float(np.mean([min(psnr(p, t), PSNR_CAP) for p, t in zip(pred, truth)]))


def video_ssim(pred: np.ndarray, truth: np.ndarray) -> float:
    """Mean over frames of per-frame SSIM."""
    _same_shape(pred, truth)
    return float(np.mean([ssim(p, t) for p, t in zip(pred, truth)]))


def _same_shape(pred: np.ndarray, truth: np.ndarray) -> None:
    if pred.shape != truth.shape:
        raise ValueError(f"prediction {pred.shape} and ground truth {truth.shape} differ in shape")
