"""CogVideoX's 3D causal VAE (diffusers ``AutoencoderKLCogVideoX``): built small and trained here (tiny), or
loaded frozen from a local CogVideoX checkpoint (full).

Conventions: videos ``(B, 3, T, H, W) float32`` in [-1, 1] with ``T = 1 + 8n`` (what round-trips: time is
compressed by 4 and diffusers decodes latents in pairs after the first); latents as the transformer takes them,
``(B, T', C, h, w)`` with ``T' = 1 + 2n``, ``h = H / 2**(len(block_out_channels) - 1)``, multiplied by the
VAE's ``scaling_factor`` (the CogVideoX convention; :func:`scale_image_latents` mirrors the I2V pipeline's quirk
for conditioning latents, so training sees what inference feeds).
"""

from __future__ import annotations


import torch
import torch.nn.functional as F

from kw.generator.config import VaeConfig
from kw.weights import load_pretrained


def build_vae(cfg: VaeConfig):
    from diffusers import AutoencoderKLCogVideoX

    if cfg.pretrained:
        return load_pretrained(AutoencoderKLCogVideoX, "train_vae.model.pretrained", cfg.pretrained, "vae")
    n = len(cfg.block_out_channels)
    return AutoencoderKLCogVideoX(
        block_out_channels=tuple(cfg.block_out_channels), latent_channels=cfg.latent_channels,
        layers_per_block=cfg.layers_per_block, norm_num_groups=cfg.norm_num_groups,
        down_block_types=("CogVideoXDownBlock3D",) * n, up_block_types=("CogVideoXUpBlock3D",) * n,
        temporal_compression_ratio=4, scaling_factor=1.0)


def spatial_factor(vae) -> int:
    return 2 ** (len(vae.config.block_out_channels) - 1)


def vae_loss(vae, batch, kl_weight: float) -> torch.Tensor:
    """L1 reconstruction + ``kl_weight`` x KL of ``batch["video"] (B, 3, T, H, W)``. (CogVideoX's VAE was trained
    with LPIPS and a GAN loss as well; both need pretrained networks that are not available offline.)"""
    video = batch["video"]
    posterior = vae.encode(video).latent_dist
    recon = vae.decode(posterior.sample()).sample
    return F.l1_loss(recon, video) + kl_weight * posterior.kl().mean() / video[0].numel()


def encode_video(vae, video: torch.Tensor, sample: bool = False) -> torch.Tensor:
    """``(B, 3, T, H, W)`` -> scaled latents ``(B, T', C, h, w)`` (posterior mode unless ``sample``)."""
    dist = vae.encode(video).latent_dist
    z = dist.sample() if sample else dist.mode()
    return (z * vae.config.scaling_factor).permute(0, 2, 1, 3, 4)


def scale_image_latents(vae, z: torch.Tensor) -> torch.Tensor:
    """Conditioning-frame latents scaled as ``CogVideoXImageToVideoPipeline.prepare_latents`` does."""
    s = vae.config.scaling_factor
    return z / s if getattr(vae.config, "invert_scale_latents", False) else z * s


def decode_latents(vae, latents: torch.Tensor) -> torch.Tensor:
    """Scaled latents ``(B, T', C, h, w)`` -> video ``(B, 3, T, H, W)`` in [-1, 1] (clamped)."""
    z = latents.permute(0, 2, 1, 3, 4) / vae.config.scaling_factor
    return vae.decode(z).sample.clamp(-1, 1)
