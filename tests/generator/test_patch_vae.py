"""The tiny profile's per-frame patch VAE: its PCA start, its pipeline interface, its saved form, and the
conditioning layouts the transformer is trained with against what the I2V pipeline feeds at inference."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from kw.generator.config import GeneratorConfig, VaeConfig
from kw.generator.model import build_scheduler, build_transformer, conditioning_latents, make_pipeline
from kw.generator.patch_vae import PatchVAE, pca_basis
from kw.generator.vae import load_vae
from kw.generator.vae import build_vae, decode_latents, encode_video, set_latent_scale


def frames_in_subspace(n: int, size: int, patch: int, rank: int, seed: int = 0) -> np.ndarray:
    """``(n, size, size, 3)`` frames whose every ``patch`` x ``patch`` patch is a mix of ``rank`` fixed patterns."""
    rng = np.random.default_rng(seed)
    patterns = rng.normal(size=(rank, patch, patch, 3))
    g = size // patch
    mix = rng.normal(size=(n, g, g, rank))
    x = np.einsum("nijr,rpqc->nipjqc", mix, patterns).reshape(n, size, size, 3)
    return (0.3 * x / np.abs(x).max()).astype(np.float32)


@settings(max_examples=10, deadline=None)
@given(patch=st.sampled_from([1, 2, 4]), rank=st.integers(1, 3), seed=st.integers(0, 100))
def test_pca_basis_is_orthonormal_and_spans_a_low_rank_patch_space(patch, rank, seed):
    frames = frames_in_subspace(6, 8, patch, rank, seed)
    mean, basis = pca_basis(frames, patch, rank)
    assert basis.shape == (rank, 3 * patch * patch) and mean.shape == (3 * patch * patch,)
    np.testing.assert_allclose(basis @ basis.T, np.eye(rank), atol=1e-5)
    n, size = frames.shape[:2]  # every centred patch, as (channel, row, column) vectors, lies in the basis' span
    g = size // patch
    patches = frames.reshape(n, g, patch, g, patch, 3).transpose(0, 1, 3, 5, 2, 4).reshape(-1, 3 * patch * patch)
    centred = patches - mean
    np.testing.assert_allclose(centred @ basis.T @ basis, centred, atol=1e-4)


def test_the_pca_start_reconstructs_frames_of_that_rank_exactly():
    """With as many latent channels as the patches' rank, the untrained model (PCA maps, zero refiners) is exact."""
    frames = frames_in_subspace(8, 16, 4, rank=5)
    vae = PatchVAE(patch_size=4, latent_channels=5, hidden_channels=8).eval()
    vae.fit_pca(frames)
    video = torch.from_numpy(frames).permute(3, 0, 1, 2)[None]  # (1, 3, T, H, W)
    with torch.no_grad():
        recon = vae.decode(vae.encode(video).latent_dist.mode()).sample
    assert torch.allclose(recon, video, atol=1e-5)
    fewer = PatchVAE(patch_size=4, latent_channels=2, hidden_channels=8).eval()
    fewer.fit_pca(frames)
    with torch.no_grad():
        assert (fewer.decode(fewer.encode(video).latent_dist.mode()).sample - video).abs().max() > 1e-2


def test_frames_are_coded_one_by_one_for_any_length():
    vae = PatchVAE(patch_size=4, latent_channels=6, hidden_channels=8).eval()
    video = torch.rand(2, 3, 7, 16, 16) * 2 - 1
    with torch.no_grad():
        z = encode_video(vae, video)
        assert z.shape == (2, 7, 6, 4, 4)
        assert decode_latents(vae, z).shape == video.shape
        alone = encode_video(vae, video[:, :, 3:4])
    assert torch.allclose(z[:, 3:4], alone, atol=1e-6)  # no mixing across frames
    assert vae.config.block_out_channels == (8, 8, 8)  # the pipeline's spatial factor: 2 ** (3 - 1) = 4


def test_a_trained_patch_vae_round_trips_through_its_folder(tmp_path):
    cfg = VaeConfig(kind="patch", patch_size=4, latent_channels=6, hidden_channels=8)
    vae = build_vae(cfg).eval()
    vae.fit_pca(frames_in_subspace(4, 16, 4, rank=6))
    factor = set_latent_scale(vae, torch.rand(4, 3, 1, 16, 16) * 2 - 1)
    vae.save_pretrained(tmp_path / "vae")
    loaded = load_vae(tmp_path, cfg)
    assert isinstance(loaded, PatchVAE) and loaded.config.scaling_factor == pytest.approx(factor)
    video = torch.rand(1, 3, 3, 16, 16) * 2 - 1
    with torch.no_grad():
        assert torch.equal(encode_video(vae, video), encode_video(loaded, video))
        assert abs(float(encode_video(loaded, video).std()) - 1) < 0.5  # scaled to about unit variance


@pytest.mark.parametrize("mode", ["first", "repeat"])
@pytest.mark.parametrize("patch_size_t,frames", [(0, 5), (2, 5), (2, 4)])
def test_training_conditions_as_the_pipeline_does_at_inference(mode, patch_size_t, frames):
    """The conditioning channels built for training equal what the I2V pipeline feeds the transformer when it
    samples (captured at the transformer's input; a near-deterministic posterior, so both see the same latent)."""
    torch.manual_seed(0)
    vae = PatchVAE(patch_size=4, latent_channels=4, hidden_channels=8, initial_logvar=-40.0).eval()
    cfg = GeneratorConfig(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=16,
        max_text_tokens=4,
        patch_size=2,
        patch_size_t=patch_size_t,
        ofs_embedding=bool(patch_size_t),
        image_conditioning=mode,
    )
    transformer = build_transformer(cfg, 4, 8, 16, 16, frames, 4)
    fed = []
    forward = transformer.forward
    transformer.forward = lambda hidden_states, **kw: (
        fed.append(hidden_states[:, :, 4:]) or forward(hidden_states, **kw)
    )
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg), image_conditioning=mode)
    pipe.set_progress_bar_config(disable=True)
    image = torch.rand(1, 3, 16, 16) * 2 - 1
    with torch.no_grad():
        pipe(
            image=(image + 1) / 2,
            prompt_embeds=torch.randn(1, 4, 8),
            height=16,
            width=16,
            num_frames=frames,
            num_inference_steps=1,
            guidance_scale=1.0,
            output_type="latent",
        )
        trained = conditioning_latents(encode_video(vae, image[:, :, None]), frames, mode, patch_size_t)
    assert fed[0].shape == trained.shape
    assert torch.allclose(fed[0], trained, atol=1e-5)
    if mode == "repeat":
        assert torch.equal(trained[:, -1], trained[:, 0])
    else:
        assert not trained[:, 1:].any()


def test_a_residual_x0_model_that_predicts_no_change_samples_the_conditioning_frame():
    """With ``residual`` and x0-prediction, a transformer that outputs zeros (no change from the conditioning
    latent) must make the pipeline return the conditioning frame at every key frame: the image latent is added back
    before decoding, exactly once, after the patch_size_t padding is dropped."""
    frames = frames_in_subspace(4, 16, 4, rank=4)
    vae = PatchVAE(patch_size=4, latent_channels=4, hidden_channels=8, initial_logvar=-40.0).eval()
    vae.fit_pca(frames)
    cfg = GeneratorConfig(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=16,
        max_text_tokens=4,
        patch_size=2,
        patch_size_t=2,
        image_conditioning="repeat",
        residual=True,
        prediction_type="sample",
    )
    transformer = build_transformer(cfg, 4, 8, 16, 16, 5, 4)
    transformer.forward = lambda hidden_states, **kw: (torch.zeros_like(hidden_states[:, :, :4]),)
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg), image_conditioning="repeat", residual=True)
    pipe.set_progress_bar_config(disable=True)
    image = torch.from_numpy(frames[:1]).permute(0, 3, 1, 2)  # (1, 3, H, W) in [-0.3, 0.3]
    with torch.no_grad():
        out = (
            pipe(
                image=(image + 1) / 2,
                prompt_embeds=torch.randn(1, 4, 8),
                height=16,
                width=16,
                num_frames=5,
                num_inference_steps=3,
                guidance_scale=1.0,
                output_type="pt",
            ).frames[0]
            * 2
            - 1
        )  # (5, 3, H, W)
    assert out.shape == (5, 3, 16, 16)
    assert torch.allclose(out, image.expand_as(out), atol=2e-3)
