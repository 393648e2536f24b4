"""PSNR / SSIM against values worked out by hand and a direct (slow) implementation of Wang et al.'s SSIM."""

import numpy as np
import pytest

from kw.evaluation.quality import PSNR_CAP, psnr, ssim, video_psnr, video_ssim


def test_psnr_known_values():
    a = np.zeros((8, 8, 3), np.uint8)
    assert psnr(a, a + 10) == pytest.approx(10 * np.log10(255**2 / 100))  # 28.1308 dB
    assert psnr(a, a + 10) == pytest.approx(28.1308, abs=1e-4)
    assert psnr(a, a) == float("inf")
    assert video_psnr(np.stack([a, a]), np.stack([a, a + 10])) == pytest.approx((PSNR_CAP + 28.1308) / 2, abs=1e-4)


def test_ssim_of_constant_images_is_the_luminance_term():
    a, b = np.full((16, 16, 3), 100, np.uint8), np.full((16, 16, 3), 110, np.uint8)
    c1 = (0.01 * 255) ** 2
    assert ssim(a, b) == pytest.approx((2 * 100 * 110 + c1) / (100**2 + 110**2 + c1), rel=1e-9)  # 0.995476
    assert ssim(a, a) == pytest.approx(1.0)


def _reference_ssim(a, b):
    """Direct evaluation over every valid 11x11 window with explicit Gaussian weights."""
    g = np.exp(-((np.arange(11) - 5) ** 2) / (2 * 1.5**2))
    w = np.outer(g, g) / np.outer(g, g).sum()
    c1, c2, n = (0.01 * 255) ** 2, (0.03 * 255) ** 2, 121
    out = []
    for ch in range(3):
        x, y = a[..., ch].astype(float), b[..., ch].astype(float)
        for i in range(x.shape[0] - 10):
            for j in range(x.shape[1] - 10):
                px, py = x[i : i + 11, j : j + 11], y[i : i + 11, j : j + 11]
                mx, my = (w * px).sum(), (w * py).sum()
                vx = ((w * px * px).sum() - mx * mx) * n / (n - 1)
                vy = ((w * py * py).sum() - my * my) * n / (n - 1)
                cxy = ((w * px * py).sum() - mx * my) * n / (n - 1)
                out.append(((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2)))
    return float(np.mean(out))


def test_ssim_matches_the_direct_definition():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (20, 18, 3), dtype=np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-30, 31, a.shape), 0, 255).astype(np.uint8)
    assert ssim(a, b) == pytest.approx(_reference_ssim(a, b), abs=1e-6)
    assert ssim(a, b) < ssim(a, a)
    assert video_ssim(np.stack([a, b]), np.stack([a, a])) == pytest.approx((1 + ssim(b, a)) / 2)


def test_shape_errors():
    with pytest.raises(ValueError, match="differ in shape"):
        video_psnr(np.zeros((2, 8, 8, 3), np.uint8), np.zeros((3, 8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="11x11"):
        ssim(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8, 3), np.uint8))
