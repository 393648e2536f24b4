"""The transport head starts near the identity (its change is a literal share of the first frame's mean), moves a
"cube" onto the marked "plate" in arrangements no training step drew (the cube's value is not at the plate's pixel,
so only a copy brings it there), and travels inside the generator through save and load."""

import math

import pytest
import torch

from kw.generator.config import GeneratorConfig
from kw.generator.lora import load_generator, save_generator
from kw.generator.model import build_transformer
from kw.generator.transport import STAY_MARGIN, TransportHead

C, H, W, TEXT_DIM = 4, 6, 6, 8


def test_the_head_starts_as_a_small_literal_pull_towards_the_mean():
    torch.manual_seed(0)
    head = TransportHead(C, 8, TEXT_DIM, frames=3)
    first = torch.randn(2, C, H, W)
    estimate, prompt = torch.randn(2, 3, C, H, W), torch.randn(2, TEXT_DIM)
    with torch.no_grad():
        delta = head(estimate, first, prompt)
    moving = 1 / (1 + math.exp(STAY_MARGIN))  # the weight off the stay slot: every pixel's query is zero
    expected = moving * (first.mean(dim=(2, 3), keepdim=True) - first)[:, None].expand(-1, 3, -1, -1, -1)
    torch.testing.assert_close(delta, expected)
    assert moving < 0.02


def arrangements(n: int, seed: int):
    """``n`` first frames of a constant table with a cube (channel 0 high) and a plate (channel 1 high) at random
    distinct pixels, and their targets: the cube on the plate, the table where the cube stood."""
    g = torch.Generator().manual_seed(seed)
    table = torch.tensor([0.0, 0.0, 1.0, -1.0])
    first = table[None, :, None, None].repeat(n, 1, H, W) + 0.05 * torch.randn(n, C, H, W, generator=g)
    target = first.clone()
    for i in range(n):
        cube, plate = torch.randperm(H * W, generator=g)[:2].tolist()
        first[i, :, cube // W, cube % W] = torch.tensor([3.0, 0.0, 0.0, 0.0])
        first[i, :, plate // W, plate % W] = torch.tensor([0.0, 3.0, 0.0, 0.0])
        target[i] = first[i]
        target[i, :, cube // W, cube % W] = table
        target[i, :, plate // W, plate % W] = first[i, :, cube // W, cube % W]
    return first, target


def test_it_learns_to_carry_the_cube_to_the_plate_in_new_arrangements():
    torch.manual_seed(0)
    head = TransportHead(C, 16, TEXT_DIM, frames=1)
    prompt = torch.zeros(1, TEXT_DIM)
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    for step in range(400):
        first, target = arrangements(16, seed=step)
        out = first[:, None] + head(first[:, None], first, prompt.expand(16, -1))
        loss = (out - target[:, None]).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    first, target = arrangements(64, seed=10_000)  # arrangements no step drew
    with torch.no_grad():
        out = first + head(first[:, None], first, prompt.expand(64, -1))[:, 0]
    plates = first[:, 1] > 1.5  # (N, H, W)
    cubes = first[:, 0] > 1.5
    assert out[:, 0][plates].mean() > 2.4  # the cube's value arrives on the plate (3 in the target)
    assert out[:, 0][cubes].abs().mean() < 0.6  # and leaves where it stood (0 in the target)
    # a model of each pixel's own neighbourhood cannot know the cube's channel-0 value (it is not there): only a copy
    error = (out - target).square().mean()
    static = (first - target).square().mean()
    assert error < 0.1 * static


@pytest.mark.parametrize("width", [0, 8])
def test_the_generator_carries_it_through_save_and_load(tmp_path, width):
    cfg = GeneratorConfig(
        num_attention_heads=2,
        attention_head_dim=16,
        num_layers=1,
        time_embed_dim=32,
        patch_size=2,
        patch_size_t=2,
        max_text_tokens=4,
        head_channels=8,
        transport=width,
    )
    torch.manual_seed(0)
    model = build_transformer(cfg, C, TEXT_DIM, 32, 32, 4, 4, latent_frames=4)
    assert hasattr(model, "transport_head") == bool(width)
    with torch.no_grad():
        for p in model.parameters():  # leave the zero start, so the round trip carries the head's weights too
            p.add_(0.01 * torch.randn_like(p))
    x, text = torch.randn(1, 4, 2 * C, 8, 8), torch.randn(1, 4, TEXT_DIM)
    call = dict(hidden_states=x, encoder_hidden_states=text, timestep=torch.tensor([999]), return_dict=False)
    save_generator(tmp_path, model, cfg)
    loaded = load_generator(tmp_path)
    assert loaded.config.transport == width
    with torch.no_grad():
        torch.testing.assert_close(loaded(**call)[0], model.eval()(**call)[0])


def test_a_negative_width_or_a_pretrained_transformer_takes_no_transport():
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="model.transport.*>= 0"):
        GeneratorConfig(transport=-1)
    with pytest.raises(ConfigError, match="model.transport.*trained from scratch"):
        GeneratorConfig(pretrained="/nonexistent", transport=32)
