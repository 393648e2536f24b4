"""Gap estimator (paper section 3.4): how many frames lie between two consecutive key frames.

A CNN encoder embeds both key frames, ``e_i = E(x_i)``, ``e_j = E(x_j)``; an MLP maps ``[e_i, e_j, e_j - e_i]``
to the gap ``j - i`` (frames, a positive real; MSE loss). The encoder is transformers' ``ResNetModel``: ResNet-50
from a local weights folder in ``full``, a small ResNet of the same code in ``tiny`` (random init).

Conventions: images ``(B, 3, H, W) float32`` in [-1, 1], upright; gaps in frames of the 81-frame clip. The encoder's
input is the profile's choice (``input_size``, ``normalise``): ``full`` resizes the short side to 224 and applies
ImageNet's mean/std, as ResNet-50 was pretrained (768x1360 -> 224x397: ~12x less compute than full resolution);
``tiny`` feeds its 64x64 frames as they are.
At rollout the K-1 predicted gaps of a trajectory are turned into integers that add up to exactly ``F - 1``
(:func:`normalise_gaps`), so key frames plus in-between frames make exactly ``F`` frames.

Reproducibility across CPUs: the encoder's convolutions run on ATen's own kernels (im2col + MKL's GEMM under the
``MKL_CBWR`` cap that importing ``kw`` sets), not oneDNN's, whose kernels and blocking depend on the CPU found;
no variable caps those. Training and inference run inside :func:`portable_kernels` (both passes: autograd picks the
backward convolution again when it runs).
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator

import numpy as np
import torch
from torch import nn

from kw.gaps.config import GapModelConfig
from kw.weights import load_pretrained


IMAGENET_MEAN = (0.485, 0.456, 0.406)  # what torchvision's / transformers' ResNet-50 was pretrained on
IMAGENET_STD = (0.229, 0.224, 0.225)


@contextmanager
def portable_kernels() -> Iterator[None]:
    """oneDNN off for the block: CPU convolutions that round the same on every x86-64 CPU under the kw caps
    (on this project's smoke ResNet also a little faster than oneDNN's). No effect on CUDA."""
    # only `enabled`: flags()'s other defaults would set oneDNN's TF32 switch, which warns on every CPU build
    with torch.backends.mkldnn.flags(enabled=False, deterministic=None, allow_tf32=None, fp32_precision=None):
        yield


class GapEstimator(nn.Module):
    def __init__(self, cfg: GapModelConfig):
        super().__init__()
        from transformers import ResNetConfig, ResNetModel

        if cfg.weights:
            self.encoder = load_pretrained(ResNetModel, "train_gap.model.weights", cfg.weights)
        else:
            self.encoder = ResNetModel(
                ResNetConfig(
                    embedding_size=cfg.embedding_size,
                    hidden_sizes=list(cfg.hidden_sizes),
                    depths=list(cfg.depths),
                    layer_type=cfg.layer_type,
                    num_channels=3,
                )
            )
        self.input_size, self.normalise = cfg.input_size, cfg.normalise
        width = self.encoder.config.hidden_sizes[-1]
        self.head = nn.Sequential(
            nn.Linear(3 * width, cfg.head_width),
            nn.GELU(),
            nn.Linear(cfg.head_width, cfg.head_width),
            nn.GELU(),
            nn.Linear(cfg.head_width, 1),
        )

    def encoder_input(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` in [-1, 1] -> what the encoder sees: short side resized to ``input_size`` (if set),
        ImageNet-normalised (if ``normalise == "imagenet"``)."""
        if self.input_size:
            h, w = images.shape[-2:]
            scale = self.input_size / min(h, w)
            size = (max(1, round(h * scale)), max(1, round(w * scale)))
            if size != (h, w):
                images = nn.functional.interpolate(
                    images, size=size, mode="bilinear", align_corners=False, antialias=scale < 1
                )
        if self.normalise == "imagenet":
            mean = images.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
            std = images.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
            images = ((images + 1) / 2 - mean) / std
        return images

    def embed(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` in [-1, 1] -> ``(B, C)`` pooled features."""
        return self.encoder(pixel_values=self.encoder_input(images)).pooler_output.flatten(1)

    def forward(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """Predicted gap ``(B,)`` frames between key frames ``first`` and ``second`` (both ``(B, 3, H, W)``)."""
        with portable_kernels():
            e = self.embed(torch.cat([first, second]))  # (2B, C)
        e_i, e_j = e.chunk(2)
        return self.head(torch.cat([e_i, e_j, e_j - e_i], dim=1)).squeeze(1)

    def consecutive(self, keyframes: torch.Tensor) -> torch.Tensor:
        """Predicted gaps ``(B, K-1)`` between consecutive key frames of ``keyframes (B, K, 3, H, W)``: each key
        frame embedded once (K embeddings, not the 2 (K - 1) of calling :meth:`forward` on the pairs)."""
        b, k = keyframes.shape[:2]
        with portable_kernels():
            e = self.embed(keyframes.reshape(b * k, *keyframes.shape[2:])).reshape(b, k, -1)  # (B, K, C)
        e_i, e_j = e[:, :-1], e[:, 1:]
        return self.head(torch.cat([e_i, e_j, e_j - e_i], dim=2)).squeeze(2)


def gap_loss(model: GapEstimator, batch) -> torch.Tensor:
    """MSE between predicted and true gaps (frames)."""
    return nn.functional.mse_loss(model(batch["first"], batch["second"]), batch["gap"].float())


def normalise_gaps(predicted: np.ndarray, total: int) -> np.ndarray:
    """Predicted gaps of one trajectory ``(K-1,) float`` -> integer gaps ``(K-1,) int64``, each >= 1, summing to
    exactly ``total`` (``F - 1``: the key frames then sit at ``0, cumsum(gaps)``, the last at ``F - 1``).

    The paper normalises at the trajectory level and truncates; precisely: every gap first gets its 1 frame;
    the other ``total - (K-1)`` frames are shared in proportion to ``max(pred - 1, 0)`` (uniformly if all are
    zero), truncated to integers, and the frames truncation left over go one each to the largest remainders
    (ties to the earlier gap). Non-finite predictions count as 0.
    """
    pred = np.asarray(predicted, np.float64).ravel()
    count = len(pred)
    if count == 0 or total < count:
        raise ValueError(f"cannot split {total} frames into {count} gaps of at least 1")
    weight = np.where(np.isfinite(pred), np.maximum(pred - 1.0, 0.0), 0.0)
    if weight.sum() <= 0:
        weight = np.ones(count)
    share = weight / weight.sum() * (total - count)
    base = np.floor(share).astype(np.int64)
    left = int(total - count - base.sum())
    order = np.lexsort((np.arange(count), -(share - base)))  # largest remainder first, then earlier
    base[order[:left]] += 1
    return base + 1
