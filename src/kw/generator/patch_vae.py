"""A per-frame patch autoencoder: the tiny profile's VAE, built to reach a useful reconstruction on a CPU in minutes.

Why not a small ``AutoencoderKLCogVideoX``: trained from scratch on a CPU it reconstructs far worse than a linear
PCA of pixel patches does untrained, and its 4x temporal compression averages key frames that lie several frames
apart (the measurements: ``docs/tiny-settings.md``). So the tiny VAE is this instead:

- **encoder**: pixel patches of ``patch_size`` x ``patch_size`` -> ``latent_channels`` numbers each, by a linear map
  (a strided convolution) initialised to the training frames' principal components (:meth:`PatchVAE.fit_pca`),
  plus a residual convolutional branch that starts at zero;
- **decoder**: the transposed map back to pixels, plus a residual convolutional refiner that starts at zero.

Training (``train_vae``) starts at the PCA reconstruction and refines it (L1 + MSE). Each frame is coded on its
own: ``temporal_compression_ratio`` is 1. The posterior is a Gaussian with a learned per-channel log-variance,
initialised very small, so the model is close to a deterministic autoencoder (as CogVideoX's trained VAE is:
its posterior std is ~0.01).

The interface is what ``CogVideoXImageToVideoPipeline`` and ``kw.generator`` use of ``AutoencoderKLCogVideoX``:
``encode(video).latent_dist``, ``decode(z).sample`` and the config fields ``scaling_factor``,
``temporal_compression_ratio``, ``invert_scale_latents`` and ``block_out_channels`` (the pipeline reads the
spatial factor as ``2 ** (len(block_out_channels) - 1)``, so its length is ``log2(patch_size) + 1``).

Conventions: videos ``(B, 3, T, H, W) float32`` in [-1, 1], any T; latents ``(B, C, T, H / p, W / p)``.
"""

from __future__ import annotations

import math
from typing import Tuple

import numpy as np
import torch
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.autoencoders.autoencoder_kl import AutoencoderKLOutput
from diffusers.models.autoencoders.vae import DecoderOutput, DiagonalGaussianDistribution
from diffusers.models.modeling_utils import ModelMixin
from torch import nn


def _residual_branch(channels: int, hidden: int, layers: int) -> nn.Sequential:
    """3x3 convolutions ``channels -> hidden ... -> channels`` whose last layer starts at zero (identity at start)."""
    mods, width = [], channels
    for _ in range(layers):
        mods += [nn.Conv2d(width, hidden, 3, padding=1), nn.SiLU()]
        width = hidden
    last = nn.Conv2d(width, channels, 3, padding=1)
    nn.init.zeros_(last.weight)
    nn.init.zeros_(last.bias)
    return nn.Sequential(*mods, last)


def pca_basis(frames: np.ndarray, patch_size: int, components: int) -> Tuple[np.ndarray, np.ndarray]:
    """Principal components of the ``patch_size`` x ``patch_size`` patches of ``frames (N, H, W, 3)`` in [-1, 1].

    Returns ``mean (3 * p * p,)`` and ``basis (components, 3 * p * p)`` (orthonormal rows), both float32, with the
    patch vector in ``(channel, row, column)`` order, as a ``Conv2d(3, C, p, stride=p)`` weight flattens it.
    Deterministic up to each component's sign, which is fixed so its largest entry is positive."""
    n, h, w, _ = frames.shape
    p = patch_size
    x = frames.reshape(n, h // p, p, w // p, p, 3).transpose(0, 1, 3, 5, 2, 4).reshape(-1, 3 * p * p)
    x = x.astype(np.float64)
    mean = x.mean(0)
    cov = np.cov(x - mean, rowvar=False)
    _, vectors = np.linalg.eigh(cov)  # eigenvalues ascending
    basis = vectors[:, ::-1][:, :components].T
    signs = np.sign(basis[np.arange(len(basis)), np.abs(basis).argmax(1)])
    return mean.astype(np.float32), (basis * signs[:, None]).astype(np.float32)


class PatchVAE(ModelMixin, ConfigMixin):
    """Per-frame patch autoencoder with the ``AutoencoderKLCogVideoX`` interface the pipeline uses."""

    @register_to_config
    def __init__(
        self,
        patch_size: int = 4,
        latent_channels: int = 16,
        hidden_channels: int = 32,
        refine_layers: int = 2,
        initial_logvar: float = -10.0,
        scaling_factor: float = 1.0,
        temporal_compression_ratio: int = 1,
        invert_scale_latents: bool = False,
        block_out_channels: Tuple[int, ...] = (),
    ):
        super().__init__()
        if patch_size < 1 or patch_size & (patch_size - 1):
            raise ValueError(f"patch_size={patch_size}: must be a power of 2")
        if temporal_compression_ratio != 1:
            raise ValueError("PatchVAE codes each frame on its own (temporal_compression_ratio 1)")
        levels = int(math.log2(patch_size)) + 1
        if len(block_out_channels) != levels:  # what the pipeline reads the spatial factor from
            self.register_to_config(block_out_channels=(hidden_channels,) * levels)
        p, c = patch_size, latent_channels
        self.encode_patches = nn.Conv2d(3, c, p, stride=p)
        self.encode_refine = _residual_branch(c, hidden_channels, refine_layers)
        self.logvar = nn.Parameter(torch.full((c,), float(initial_logvar)))
        self.decode_patches = nn.ConvTranspose2d(c, 3, p, stride=p, bias=False)
        self.patch_mean = nn.Parameter(torch.zeros(1, 3, p, p))  # added to every decoded patch
        self.decode_refine = _residual_branch(3, hidden_channels, refine_layers)

    @torch.no_grad()
    def fit_pca(self, frames: np.ndarray) -> None:
        """Set both linear maps to the PCA of ``frames (N, H, W, 3)`` in [-1, 1]: ``z = B (x - mean)``,
        ``x = B^T z + mean`` per patch (the best linear code of this size for these frames)."""
        p, c = self.config.patch_size, self.config.latent_channels
        mean, basis = pca_basis(frames, p, c)
        weight = torch.from_numpy(basis).view(c, 3, p, p)
        self.encode_patches.weight.copy_(weight)
        self.encode_patches.bias.copy_(-(torch.from_numpy(basis) @ torch.from_numpy(mean)))
        self.decode_patches.weight.copy_(weight)
        self.patch_mean.copy_(torch.from_numpy(mean).view(1, 3, p, p))

    @staticmethod
    def _frames(video: torch.Tensor) -> Tuple[torch.Tensor, int]:
        b, ch, t, h, w = video.shape
        return video.permute(0, 2, 1, 3, 4).reshape(b * t, ch, h, w), t

    @staticmethod
    def _video(frames: torch.Tensor, t: int) -> torch.Tensor:
        bt, ch, h, w = frames.shape
        return frames.view(bt // t, t, ch, h, w).permute(0, 2, 1, 3, 4)

    def encode(self, x: torch.Tensor, return_dict: bool = True):
        """``(B, 3, T, H, W)`` -> posterior over ``(B, C, T, H / p, W / p)``."""
        frames, t = self._frames(x)
        z = self.encode_patches(frames)
        z = z + self.encode_refine(z)
        mean = self._video(z, t)
        logvar = self.logvar.view(1, -1, 1, 1, 1).expand_as(mean)
        dist = DiagonalGaussianDistribution(torch.cat([mean, logvar], dim=1))
        return AutoencoderKLOutput(latent_dist=dist) if return_dict else (dist,)

    def decode(self, z: torch.Tensor, return_dict: bool = True):
        """``(B, C, T, h, w)`` -> ``(B, 3, T, h * p, w * p)`` (not clamped)."""
        frames, t = self._frames(z)
        x = self.decode_patches(frames) + self.patch_mean.repeat(1, 1, frames.shape[2], frames.shape[3])
        x = x + self.decode_refine(x)
        video = self._video(x, t)
        return DecoderOutput(sample=video) if return_dict else (video,)

    def enable_tiling(self, *args, **kwargs) -> None:
        """Frames are coded patch by patch already: nothing to tile."""
