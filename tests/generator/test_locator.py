"""The scene locator: its maps are distributions over pixels with a literal soft-argmax, it learns to point at the
named one of two "cubes" in arrangements no training step drew (a per-pixel reader cannot remember where a cube stood),
and inside the generator it adds its plan loss to the diffusion loss and survives save and load."""

import pytest
import torch

from kw.generator.config import GeneratorConfig
from kw.generator.locator import SceneLocator
from kw.generator.lora import load_generator, save_generator
from kw.generator.model import build_transformer

C, H, W, TEXT_DIM = 4, 8, 8, 8


def test_a_delta_map_points_at_its_pixel_and_the_maps_peak_at_one():
    one_hot = torch.zeros(1, 2, H, W)
    one_hot[0, 0, 0, W - 1] = 1  # top-right pixel
    one_hot[0, 1, H - 1, 0] = 1  # bottom-left pixel
    torch.testing.assert_close(SceneLocator.points(one_hot), torch.tensor([[[1.0, -1.0], [-1.0, 1.0]]]))
    torch.manual_seed(0)
    locator = SceneLocator(C, 3, TEXT_DIM, frames=2)
    first, prompt = torch.randn(2, C, H, W), torch.randn(2, TEXT_DIM)
    probabilities = locator.probabilities(first, prompt)
    torch.testing.assert_close(probabilities.sum(dim=(2, 3)), torch.ones(2, 3))
    torch.testing.assert_close(locator(first, prompt).amax(dim=(2, 3)), torch.ones(2, 3))
    assert locator.plan(probabilities, prompt, 2).shape == (2, 2, 3)
    with pytest.raises(ValueError, match="3 latent frames, a plan of 2"):
        locator.plan(probabilities, prompt, 3)


def two_cubes(n: int, seed: int):
    """``n`` latents of a noisy table with a cube of code A and one of code B at random distinct pixels, a one-hot
    prompt naming one of them, and the named cube's ``(u, v)`` in ``[-1, 1]`` (then 0) as the plan's target."""
    g = torch.Generator().manual_seed(seed)
    first = 0.1 * torch.randn(n, C, H, W, generator=g)
    codes = torch.tensor([[2.0, 0.0, 1.0, 0.0], [0.0, 2.0, 1.0, 0.0]])
    named = torch.randint(0, 2, (n,), generator=g)
    prompt = torch.zeros(n, TEXT_DIM)
    prompt[torch.arange(n), named] = 1
    target = torch.zeros(n, 1, 3)
    for i in range(n):
        pixels = torch.randperm(H * W, generator=g)[:2].tolist()
        for cube, pixel in enumerate(pixels):
            first[i, :, pixel // W, pixel % W] = codes[cube]
        row, col = divmod(pixels[int(named[i])], W)
        target[i, 0, :2] = torch.tensor([2 * col / (W - 1) - 1, 2 * row / (H - 1) - 1])
    return first, prompt, target


def test_it_learns_to_point_at_the_named_cube_in_new_arrangements():
    torch.manual_seed(0)
    locator = SceneLocator(C, 2, TEXT_DIM, frames=1, hidden=16)
    opt = torch.optim.Adam(locator.parameters(), lr=1e-2)
    for step in range(300):
        first, prompt, target = two_cubes(32, seed=step)
        plan = locator.plan(locator.probabilities(first, prompt), prompt, 1)
        loss = (plan - target).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    first, prompt, target = two_cubes(128, seed=10_000)  # arrangements no step drew
    with torch.no_grad():
        plan = locator.plan(locator.probabilities(first, prompt), prompt, 1)
    error = (plan - target)[..., :2].norm(dim=-1).mean()
    guess = (target[..., :2] - target[..., :2].mean(dim=0)).norm(dim=-1).mean()  # the best constant's error
    assert error < 0.2 * guess  # the pixel pitch is 2 / 7 = 0.29: within a pixel of the named cube
    assert error < 0.29


def small_config(**overrides) -> GeneratorConfig:
    return GeneratorConfig(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=32,
        patch_size=2,
        patch_size_t=2,
        max_text_tokens=4,
        head_channels=8,
        **overrides,
    )


@pytest.mark.parametrize("maps", [0, 3])
def test_the_generator_carries_it_through_save_and_load(tmp_path, maps):
    cfg = small_config(locator=maps)
    torch.manual_seed(0)
    model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 4, 4, latent_frames=4)
    assert hasattr(model, "scene_locator") == bool(maps)
    with torch.no_grad():
        for p in model.parameters():  # leave the zero start, so the round trip carries the locator's weights too
            p.add_(0.01 * torch.randn_like(p))
    x, text = torch.randn(1, 4, 2 * C, 8, 8), torch.randn(1, 4, TEXT_DIM)
    call = dict(hidden_states=x, encoder_hidden_states=text, timestep=torch.tensor([999]), return_dict=False)
    save_generator(tmp_path, model, cfg)
    loaded = load_generator(tmp_path)
    assert loaded.config.locator == maps
    with torch.no_grad():
        out = model.eval()(**call)[0]
        torch.testing.assert_close(loaded(**call)[0], out)
    assert out.shape == (1, 4, C, 8, 8)
    assert (model.last_plan is None) == (not maps)
    if maps:
        assert model.last_plan.shape == (1, 4, 3)


def test_the_plan_loss_is_added_with_its_weight():
    from types import SimpleNamespace

    from kw.generator.model import GeneratorLoss, build_scheduler

    torch.manual_seed(0)
    batch = {
        "latent_mean": torch.randn(2, 4, C, 8, 8),
        "latent_std": torch.full((2, 4, C, 8, 8), 0.1),
        "image_latents": torch.randn(2, 1, C, 8, 8).expand(-1, 4, -1, -1, -1).contiguous(),
        "prompt_embeds": torch.randn(2, 4, TEXT_DIM),
        "plan_targets": torch.randn(2, 4, 3),
    }
    losses, plans = {}, {}
    for weight in (0.0, 2.0):
        cfg = small_config(locator=2, locator_weight=weight, text_dropout=0.0)
        torch.manual_seed(0)
        model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 4, 4, latent_frames=4)
        pipeline = SimpleNamespace(
            scheduler=build_scheduler(cfg),
            _prepare_rotary_positional_embeddings=lambda h, w, t, device: None,
        )
        loss = GeneratorLoss(pipeline, cfg, torch.zeros(4, TEXT_DIM), 32, 32)
        torch.manual_seed(1)
        losses[weight] = loss(model, batch)
        plans[weight] = model.last_plan
    torch.testing.assert_close(plans[0.0], plans[2.0])
    plan_mse = (plans[2.0] - batch["plan_targets"]).square().mean().double()
    torch.testing.assert_close(losses[2.0].double() - losses[0.0].double(), 2.0 * plan_mse, rtol=1e-5, atol=1e-6)


def test_a_negative_count_a_pretrained_transformer_or_mirrored_clips_take_no_locator():
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="model.locator.*>= 0"):
        GeneratorConfig(locator=-1)
    with pytest.raises(ConfigError, match="model.locator_weight.*>= 0"):
        GeneratorConfig(locator=2, locator_weight=-1.0)
    with pytest.raises(ConfigError, match="model.locator.*no pretrained"):
        GeneratorConfig(pretrained="/nonexistent", locator=4)
    with pytest.raises(ConfigError, match="model.locator.*unmirrored"):
        GeneratorConfig(mirror_augment=True, locator=4)
