"""The generator's path (``train_generator.model.path``): literal bumps at image points, the end effector projected
into the prepared image by its raw file's camera, a transformer that reads the given path while training and its
own plan's when sampling, the path's plan loss, and the option's refusals."""

import contextlib
import json
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import torch

from kw.data.prepared_split import PreparedEpisode, PreparedWriter
from kw.errors import InputError
from kw.generator.config import GeneratorConfig
from kw.generator.locator import path_maps
from kw.generator.lora import load_generator, save_generator
from kw.generator.model import GeneratorLoss, build_scheduler, build_transformer
from kw.generator.train import path_targets

C, TEXT_DIM = 4, 8


def test_a_bump_peaks_at_its_pixel_and_falls_by_its_sigma():
    # pixel (row 1, column 2) of a 4x4 grid is centred at u = (2 * 2 + 1) / 4 - 1, v = (2 * 1 + 1) / 4 - 1
    maps = path_maps(torch.tensor([[[0.25, -0.25], [-1.0, -1.0]]]), 4, 4, sigma=1.0)
    assert maps.shape == (1, 2, 1, 4, 4)
    first = maps[0, 0, 0]
    assert first[1, 2] == pytest.approx(1.0)
    assert first[1, 3] == pytest.approx(np.exp(-0.5)) and first[0, 2] == pytest.approx(np.exp(-0.5))
    assert first[0, 0] == pytest.approx(np.exp(-(1 + 4) / 2))
    # the top-left corner: half a pixel from the first pixel's centre on each axis
    assert maps[0, 1, 0, 0, 0] == pytest.approx(np.exp(-0.25))


def write_split(tmp_path, camera: dict | None):
    """A raw file with ``camera`` (or none) and a prepared 64x64 split of one episode whose end effector stands at
    three known places."""
    raw = tmp_path / "raw" / "suite" / "task.hdf5"
    raw.parent.mkdir(parents=True)
    with h5py.File(raw, "w") as f:
        group = f.create_group("data")
        if camera is not None:
            group.attrs["cameras"] = json.dumps({"agentview_rgb": camera})
    ee = np.zeros((5, 3))
    ee[2] = (3.2, 0.0, 0.0)  # u 64 + 32 of 128 -> 48 of 64
    ee[4] = (0.0, -6.4, 0.0)  # v 64 + 64 of 128 -> the bottom edge
    episode = PreparedEpisode(
        frames=np.zeros((5, 64, 64, 3), np.uint8),
        states={"ee_pos": ee},
        steps=np.arange(5),
        instruction="pick",
        suite="suite",
        task="task",
        source="suite/task.hdf5",
        demo="demo_0",
        raw_steps=5,
        kept_steps=5,
    )
    with PreparedWriter(tmp_path / "train.h5", 5, 64, 64, {"ee_pos": 3}, fps=16) as writer:
        writer.append(episode)
    return tmp_path / "train.h5", tmp_path / "raw"


CAMERA = {  # a 128x128 camera: 10 pixels a metre, the origin at the image's centre
    "K": [[10.0, 0.0, 64.0], [0.0, 10.0, 64.0], [0.0, 0.0, 1.0]],
    "world_to_pixel": [[10.0, 0.0, 0.0, 64.0], [0.0, -10.0, 0.0, 64.0], [0.0, 0.0, 0.0, 1.0]],
    "moving": False,
}


def test_the_path_is_the_end_effector_projected_into_the_prepared_image(tmp_path):
    prepared, raw = write_split(tmp_path, CAMERA)
    points = path_targets(prepared, raw, np.array([[0, 2, 4]]), patch_size_t=2)
    # three key frames padded in front to four latent frames (the first repeated), as the latents are
    expected = torch.tensor([[[0.0, 0.0], [0.0, 0.0], [0.5, 0.0], [0.0, 1.0]]])
    torch.testing.assert_close(points, expected)


def test_a_raw_file_without_a_camera_is_named_with_its_key(tmp_path):
    prepared, raw = write_split(tmp_path, None)
    with pytest.raises(InputError, match=r"task\.hdf5: data\.attrs\['cameras'\]\['agentview_rgb'\]"):
        path_targets(prepared, raw, np.array([[0, 2, 4]]), patch_size_t=2)


def small_config(**overrides) -> GeneratorConfig:
    base = dict(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=32,
        patch_size=2,
        patch_size_t=2,
        max_text_tokens=4,
        head_channels=8,
        locator=2,
        path=True,
    )
    return GeneratorConfig(**{**base, **overrides})


def test_the_generator_reads_the_given_path_and_else_its_plan_through_save_and_load(tmp_path):
    cfg = small_config()
    torch.manual_seed(0)
    model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 4, 4, latent_frames=4).eval()
    with torch.no_grad():
        for p in model.parameters():  # leave the zero start, so every input reaches the output
            p.add_(0.05 * torch.randn_like(p))
    x, text = torch.randn(1, 4, 2 * C, 8, 8), torch.randn(1, 4, TEXT_DIM)
    call = dict(hidden_states=x, encoder_hidden_states=text, timestep=torch.tensor([999]), return_dict=False)
    with torch.no_grad():
        own = model(**call)[0]
        assert model.last_plan.shape == (1, 4, 5)  # the end effector (3) and its image point (2) per latent frame
        planned = model.last_plan[..., 3:].clone()
        with model.path_given(planned):
            torch.testing.assert_close(model(**call)[0], own)  # the plan's path is what it reads by itself
        with model.path_given(torch.full((1, 4, 2), 0.9)):
            elsewhere = model(**call)[0]
        assert model.given_path is None  # the block ends the given path
        assert (elsewhere - own).abs().max() > 1e-4
    save_generator(tmp_path, model, cfg)
    loaded = load_generator(tmp_path)
    assert loaded.config.path
    with torch.no_grad():
        torch.testing.assert_close(loaded(**call)[0], own)


def test_the_path_joins_the_plan_loss_and_training_shows_the_true_path():
    torch.manual_seed(0)
    batch = {
        "latent_mean": torch.randn(2, 4, C, 8, 8),
        "latent_std": torch.full((2, 4, C, 8, 8), 0.1),
        "image_latents": torch.randn(2, 1, C, 8, 8).expand(-1, 4, -1, -1, -1).contiguous(),
        "prompt_embeds": torch.randn(2, 4, TEXT_DIM),
        "plan_targets": torch.randn(2, 4, 3),
        "path_targets": torch.rand(2, 4, 2) * 2 - 1,
    }
    losses, plans, seen = {}, {}, {}
    for weight in (0.0, 2.0):
        cfg = small_config(locator_weight=weight, text_dropout=0.0, path_jitter=0.0)
        torch.manual_seed(0)
        model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 4, 4, latent_frames=4)
        read = []
        original = model.forward

        def spy(*args, model=model, original=original, read=read, **kwargs):
            read.append(None if model.given_path is None else model.given_path.clone())
            return original(*args, **kwargs)

        model.forward = spy
        pipeline = SimpleNamespace(
            scheduler=build_scheduler(cfg), _prepare_rotary_positional_embeddings=lambda h, w, t, device: None
        )
        loss = GeneratorLoss(pipeline, cfg, torch.zeros(4, TEXT_DIM), 32, 32)
        torch.manual_seed(1)
        losses[weight], plans[weight], seen[weight] = loss(model, batch), model.last_plan, read
    torch.testing.assert_close(seen[2.0][0], batch["path_targets"])  # the true path, no jitter asked
    targets = torch.cat([batch["plan_targets"], batch["path_targets"]], dim=-1)
    plan_mse = (plans[2.0] - targets).square().mean().double()
    torch.testing.assert_close(losses[2.0].double() - losses[0.0].double(), 2.0 * plan_mse, rtol=1e-5, atol=1e-6)


def test_a_path_needs_a_locator_and_a_jitter_of_at_least_0():
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="model.path.*needs model.locator"):
        GeneratorConfig(path=True)
    with pytest.raises(ConfigError, match="model.path_jitter.*>= 0"):
        GeneratorConfig(locator=2, path=True, path_jitter=-0.1)


def cube_paths(n: int, seed: int):
    """``n`` latent clips ``(4, C, 8, 8)`` of a cube (a fixed code) at a random pixel in each latent frame on an
    empty table, their conditioning (the first latent frame, then zeros) and the path through the cube's pixels."""
    g = torch.Generator().manual_seed(seed)
    code = torch.tensor([2.0, 0.0, 1.0, 0.0])
    pixels = torch.randint(0, 64, (n, 4), generator=g)
    latents = torch.zeros(n, 4, C, 8, 8)
    rows, cols = pixels // 8, pixels % 8
    for i in range(n):
        for t in range(4):
            latents[i, t, :, rows[i, t], cols[i, t]] = code
    condition = torch.zeros_like(latents)
    condition[:, 0] = latents[:, 0]
    path = torch.stack([(2 * cols + 1) / 8 - 1, (2 * rows + 1) / 8 - 1], dim=-1).float()
    return latents, condition, path, pixels


@pytest.mark.parametrize("path", [True, False])
def test_a_generator_shown_the_path_draws_the_cube_on_paths_it_never_saw(path):
    """One sampling step from pure noise, on 64 paths no training step drew: with the path given, the cube's
    brightest pixel is where the path says in most later frames; without it, at chance (1 in 64)."""
    cfg = small_config(path=path, locator_weight=0.0, text_dropout=0.0, path_jitter=0.0, pure_noise_share=0.5)
    torch.manual_seed(0)
    model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 4, 4, latent_frames=4)
    scheduler = build_scheduler(cfg)
    pipeline = SimpleNamespace(scheduler=scheduler, _prepare_rotary_positional_embeddings=lambda h, w, t, d: None)
    loss_fn = GeneratorLoss(pipeline, cfg, torch.zeros(4, TEXT_DIM), 32, 32)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    prompts = torch.zeros(16, 4, TEXT_DIM)
    for step in range(300):
        latents, condition, points, _ = cube_paths(16, seed=step)
        batch = {
            "latent_mean": latents,
            "latent_std": torch.zeros_like(latents),
            "image_latents": condition,
            "prompt_embeds": prompts,
            "plan_targets": torch.zeros(16, 4, 3),
            "path_targets": points,
        }
        loss = loss_fn(model, batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    latents, condition, points, pixels = cube_paths(64, seed=10_000)
    top = torch.full((64,), scheduler.config.num_train_timesteps - 1)
    noisy = torch.randn(latents.shape, generator=torch.Generator().manual_seed(1))
    model.eval()
    with torch.no_grad(), model.path_given(points) if path else contextlib.nullcontext():
        out = model(
            hidden_states=torch.cat([noisy, condition], 2),
            encoder_hidden_states=torch.zeros(64, 4, TEXT_DIM),
            timestep=top,
            return_dict=False,
        )[0]
    x0 = scheduler.get_velocity(out, noisy, top)  # v-prediction -> x0, as the loss reads it
    drawn = x0[:, 1:, 0].flatten(2).argmax(-1)  # (64, 3): the brightest pixel of the cube's channel per frame
    hits = (drawn == pixels[:, 1:]).float().mean().item()
    if path:
        assert hits > 0.8, hits  # measured 1.0
    else:
        assert hits < 0.1, hits  # measured 0.016, chance 1 in 64
