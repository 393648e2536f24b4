"""The video VAE: CogVideoX's 3D causal VAE (diffusers ``AutoencoderKLCogVideoX``), loaded frozen from a local
CogVideoX checkpoint (full) or built small and trained here; or the per-frame ``kw.generator.patch_vae.PatchVAE``
(tiny). Both are used through the same interface (``encode(video).latent_dist``, ``decode(z).sample``, config
``scaling_factor`` / ``temporal_compression_ratio`` / ``block_out_channels``).

Conventions: videos ``(B, 3, T, H, W) float32`` in [-1, 1]; with CogVideoX's VAE ``T = 1 + 8n`` (what round-trips:
time is compressed by 4 and diffusers decodes latents in pairs after the first), with the patch VAE any T. Latents
as the transformer takes them, ``(B, T', C, h, w)`` with ``h = H / 2**(len(block_out_channels) - 1)``, multiplied
by the VAE's ``scaling_factor`` (the CogVideoX convention; :func:`scale_image_latents` mirrors the I2V pipeline's
quirk for conditioning latents, so training sees what inference feeds).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F

from kw.generator.config import VaeConfig
from kw.weights import load_pretrained


def vae_class(cfg: VaeConfig):
    """The model class of ``cfg`` (what its saved folder is loaded with)."""
    if cfg.kind == "patch" and not cfg.pretrained:
        from kw.generator.patch_vae import PatchVAE

        return PatchVAE
    from diffusers import AutoencoderKLCogVideoX

    return AutoencoderKLCogVideoX


def build_vae(cfg: VaeConfig):
    if cfg.pretrained:
        return load_pretrained(vae_class(cfg), "train_vae.model.pretrained", cfg.pretrained, "vae")
    if cfg.kind == "patch":
        return vae_class(cfg)(
            patch_size=cfg.patch_size,
            latent_channels=cfg.latent_channels,
            hidden_channels=cfg.hidden_channels,
            refine_layers=cfg.refine_layers,
        )
    from diffusers import AutoencoderKLCogVideoX

    n = len(cfg.block_out_channels)
    return AutoencoderKLCogVideoX(
        block_out_channels=tuple(cfg.block_out_channels),
        latent_channels=cfg.latent_channels,
        layers_per_block=cfg.layers_per_block,
        norm_num_groups=cfg.norm_num_groups,
        down_block_types=("CogVideoXDownBlock3D",) * n,
        up_block_types=("CogVideoXUpBlock3D",) * n,
        temporal_compression_ratio=4,
        scaling_factor=1.0,
    )


def load_vae(vae_dir: str | Path, cfg: VaeConfig):
    """The pipeline's VAE, frozen: the checkpoint's (``cfg.pretrained``) or the one ``train_vae`` wrote."""
    if cfg.pretrained:
        vae = build_vae(cfg)
    else:
        vae = load_pretrained(vae_class(cfg), "vae model folder (train_vae's output)", vae_dir, "vae")
    return vae.requires_grad_(False).eval()


def spatial_factor(vae) -> int:
    return 2 ** (len(vae.config.block_out_channels) - 1)


def vae_loss(vae, batch, kl_weight: float, mse_weight: float = 0.0) -> torch.Tensor:
    """L1 (+ ``mse_weight`` x MSE) reconstruction + ``kl_weight`` x KL of ``batch["video"] (B, 3, T, H, W)``.
    (CogVideoX's VAE was trained with LPIPS and a GAN loss as well; both need pretrained networks that are not
    available offline.)"""
    video = batch["video"]
    posterior = vae.encode(video).latent_dist
    recon = vae.decode(posterior.sample()).sample
    loss = F.l1_loss(recon, video) + kl_weight * posterior.kl().mean() / video[0].numel()
    return loss + mse_weight * F.mse_loss(recon, video) if mse_weight else loss


@torch.no_grad()
def set_latent_scale(vae, videos: torch.Tensor) -> float:
    """Set ``vae.config.scaling_factor`` to 1 / the std of the posterior means of ``videos (B, 3, T, H, W)``, so
    the transformer's latents have unit variance (what the noise schedule assumes; diffusers' VAEs record it the
    same way). Returns the factor."""
    z = torch.cat([vae.encode(videos[i : i + 64]).latent_dist.mode().float() for i in range(0, len(videos), 64)])
    factor = float(1.0 / z.std())
    vae.register_to_config(scaling_factor=factor)
    return factor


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
