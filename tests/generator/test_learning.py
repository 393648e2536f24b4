"""The generator side can learn: the VAE and the I2V transformer each overfit a handful of toy clips until their
reconstruction beats a stated PSNR. These fail when learning is broken (a detached or mis-targeted loss, a
conditioning the sampler does not see as training did), which a loss that merely falls would not show."""

import numpy as np
import torch

from kw.evaluation.quality import psnr
from kw.generator.config import GeneratorConfig, VaeConfig
from kw.generator.model import (
    CachedClips,
    GeneratorLoss,
    build_scheduler,
    build_transformer,
    cache_clips,
    make_pipeline,
)
from kw.generator.vae import build_vae, decode_latents, encode_video, vae_loss
from kw.training.config import LoopConfig
from kw.training.loop import fit, seed_everything
from kw.visual.tensors import to_model, to_uint8

SIZE, FRAMES = 16, 9
PATCH_STEPS, PATCH_PSNR, PATCH_GAIN = 300, 26.5, 3.0  # measured: 23.8 dB (PCA) -> 28.0


def toy_clips(n: int = 2) -> list:
    """``n`` clips ``(9, 16, 16, 3) uint8``: a coloured square sliding over a two-tone background, one direction
    and colour per clip (structure a model can learn, unlike noise)."""
    clips = []
    for c in range(n):
        rng = np.random.default_rng(c)
        base = np.zeros((SIZE, SIZE, 3), np.uint8)
        base[: SIZE // 2] = rng.integers(40, 120, 3)
        base[SIZE // 2 :] = rng.integers(120, 200, 3)
        colour = np.eye(3, dtype=np.uint8)[c % 3] * 220 + 30
        clip = np.repeat(base[None], FRAMES, axis=0)
        for t in range(FRAMES):
            x = 2 + t if c % 2 == 0 else SIZE - 7 - t
            clip[t, 5:10, max(x, 0) : x + 5] = colour
        clips.append(clip)
    return clips


def video(x: torch.Tensor) -> np.ndarray:
    """``(3, T, H, W)`` in [-1, 1] -> ``(T, H, W, 3) uint8``."""
    return to_uint8(x.permute(1, 0, 2, 3))


def train_vae_on(clips, steps: int):
    seed_everything(0)
    vae = build_vae(VaeConfig(block_out_channels=[8, 8, 16], latent_channels=4, norm_num_groups=4))
    data = [{"video": to_model(c).permute(1, 0, 2, 3)} for c in clips]
    loop = LoopConfig(steps=steps, batch_size=len(clips), lr=3e-3, checkpoint_every=0, log_every=50)
    return vae, loop, data


def vae_psnr(vae, clips) -> float:
    vae.eval()
    with torch.no_grad():
        x = torch.stack([to_model(c).permute(1, 0, 2, 3) for c in clips])
        recon = decode_latents(vae, encode_video(vae, x))
    return float(np.mean([psnr(video(r), c) for r, c in zip(recon, clips)]))


def test_the_vae_overfits_a_few_clips(tmp_path):
    clips = toy_clips()
    vae, loop, data = train_vae_on(clips, steps=400)
    before = vae_psnr(vae, clips)
    vae.train()
    fit(vae, lambda m, b: vae_loss(m, b, kl_weight=1e-6), data, loop, tmp_path, "vae", desc="vae")
    after = vae_psnr(vae, clips)
    assert after > 27.0, (before, after)
    assert after > before + 10


def test_the_patch_vae_learns_beyond_its_pca_start(tmp_path):
    """The tiny profile's VAE starts at the best linear code (PCA) of its size; training its refiners must then
    improve on it, so a broken loss (detached, mis-targeted) shows as no gain over the start."""
    clips = toy_clips(3)
    seed_everything(0)
    vae = build_vae(VaeConfig(kind="patch", patch_size=4, latent_channels=6, hidden_channels=16))
    vae.fit_pca(np.concatenate(clips).astype(np.float32) / 127.5 - 1)
    start = vae_psnr(vae, clips)
    data = [{"video": to_model(c).permute(1, 0, 2, 3)} for c in clips]
    loop = LoopConfig(steps=PATCH_STEPS, batch_size=len(clips), lr=2e-3, checkpoint_every=0, log_every=50)
    vae.train()
    fit(vae, lambda m, b: vae_loss(m, b, kl_weight=1e-6, mse_weight=1.0), data, loop, tmp_path, "vae", desc="vae")
    after = vae_psnr(vae, clips)
    assert after > PATCH_PSNR, (start, after)
    assert after > start + PATCH_GAIN, (start, after)


TOY = dict(
    num_attention_heads=2,
    attention_head_dim=16,
    num_layers=2,
    time_embed_dim=32,
    max_text_tokens=4,
    text_dropout=0.0,
    image_noise_std=0.1,
)
TEXT_DIM = 8


def sharp_posterior(vae):
    """An untrained VAE's posterior std is ~1 (its KL prior), so latents sampled from it (in training, and by the
    pipeline for the conditioning frame) would carry little of the clip; a trained one's is ~0.01 (0.0097 mean on
    the default run's VAE). Give this one that sharpness by lowering its log-variance output by 10 (std x 0.007)."""
    with torch.no_grad():
        conv = vae.encoder.conv_out.conv
        conv.bias[vae.config.latent_channels :] -= 10.0
    return vae


def sample(pipe, clips, prompts, steps: int = 10) -> list:
    """The pipeline's key frames for each clip's first frame and prompt: ``(9, 16, 16, 3) uint8`` each."""
    first = torch.stack([to_model(c[0]) for c in clips])
    out = pipe(
        image=(first + 1) / 2,
        prompt_embeds=prompts,
        height=SIZE,
        width=SIZE,
        num_frames=FRAMES,
        num_inference_steps=steps,
        guidance_scale=1.0,
        output_type="pt",
        generator=torch.Generator().manual_seed(0),
    ).frames  # (B, K, 3, H, W) in [0, 1]
    return [to_uint8(v * 2 - 1) for v in out]


def test_the_generator_overfits_a_few_clips(tmp_path):
    """Through a fixed, untrained VAE (given a trained one's posterior sharpness), the transformer must learn to
    produce each clip's latents from its first frame and prompt: sampled clips are compared with the VAE's own
    decoding of the clips, the best any generator can do through that decoder."""
    clips = toy_clips()
    seed_everything(0)
    vae = sharp_posterior(build_vae(VaeConfig(block_out_channels=[4, 8, 8], norm_num_groups=4)).eval())
    cfg = GeneratorConfig(**TOY)
    cache = cache_clips(vae, clips, cfg, seed=0)
    transformer = build_transformer(cfg, vae.config.latent_channels, TEXT_DIM, SIZE, SIZE, FRAMES, 4)
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg))
    pipe.set_progress_bar_config(disable=True)
    prompts = torch.randn(len(clips), 4, TEXT_DIM, generator=torch.Generator().manual_seed(1))
    data = CachedClips(cache, prompts, np.arange(len(clips)))
    with torch.no_grad():
        target = [video(v) for v in decode_latents(vae, cache["latent_mean"])]

    def score():
        transformer.eval()
        with torch.no_grad():
            return float(np.mean([psnr(s, t) for s, t in zip(sample(pipe, clips, prompts), target)]))

    before = score()
    transformer.train()
    loss = GeneratorLoss(pipe, cfg, torch.zeros(4, TEXT_DIM), SIZE, SIZE)
    loop = LoopConfig(steps=800, batch_size=len(clips), lr=2e-3, checkpoint_every=0, log_every=100)
    fit(transformer, loss, data, loop, tmp_path, "generator", desc="generator")
    after = score()
    assert after > 28.0, (before, after)  # 31.7 dB measured; 15.4 before training
    assert after > before + 10
