"""FILM interpolator: warping, shapes, any number of in-between frames, learning, save/load, FILM's full size."""

import pytest
import torch
from safetensors.torch import load_file, save_file

from kw.config import ConfigError
from kw.interp.config import FilmConfig
from kw.interp.film import FILM, film_loss, interpolate, ssim_loss, warp

TINY = FilmConfig(pyramid_levels=3, fusion_pyramid_levels=3, specialized_levels=1, sub_levels=2, filters=8,
                  flow_convs=[1, 1], flow_filters=[8, 8])
FULL = dict(pyramid_levels=7, fusion_pyramid_levels=5, specialized_levels=3, sub_levels=4, filters=64,
            flow_convs=[3, 3, 3, 3], flow_filters=[32, 64, 128, 256])


def test_warp_zero_flow_is_identity_and_integer_flow_shifts():
    img = torch.arange(2 * 3 * 5 * 6, dtype=torch.float32).reshape(2, 3, 5, 6)
    assert torch.allclose(warp(img, torch.zeros(2, 2, 5, 6)), img, atol=1e-4)
    flow = torch.zeros(2, 2, 5, 6)
    flow[:, 0] = 1.0  # out[y, x] = img[y, x + 1]
    assert torch.allclose(warp(img, flow)[..., :-1], img[..., 1:], atol=1e-4)


def test_shapes_times_and_size_check():
    torch.manual_seed(0)
    model = FILM(TINY).eval()
    a, b = torch.rand(1, 3, 16, 16) * 2 - 1, torch.rand(1, 3, 16, 16) * 2 - 1
    frames = interpolate(model, a[0], b[0], 5)
    assert frames.shape == (5, 3, 16, 16) and frames.abs().max() <= 1
    assert interpolate(model, a[0], b[0], 0).shape == (0, 3, 16, 16)
    with pytest.raises(ValueError, match="divisible by 4"):
        model(torch.zeros(1, 3, 18, 16), torch.zeros(1, 3, 18, 16), torch.tensor([0.5]))


def test_a_few_steps_reduce_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    model = FILM(TINY)
    base = torch.rand(4, 3, 16, 16) * 2 - 1
    batch = {"first": base, "second": torch.roll(base, 2, dims=-1), "middle": torch.roll(base, 1, dims=-1),
             "t": torch.full((4,), 0.5)}
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    start = float(film_loss(model, batch).detach())
    for _ in range(40):
        opt.zero_grad()
        film_loss(model, batch).backward()
        opt.step()
    assert float(film_loss(model, batch).detach()) < 0.6 * start


def test_ssim_loss_is_zero_for_identical_images_and_grows_with_noise():
    x = torch.rand(2, 3, 16, 16) * 2 - 1
    assert float(ssim_loss(x, x)) == pytest.approx(0.0, abs=1e-5)
    assert float(ssim_loss(x, x + 0.1 * torch.randn_like(x))) < float(ssim_loss(x, torch.rand_like(x) * 2 - 1))


def test_save_load_round_trip(tmp_path):
    torch.manual_seed(3)
    model = FILM(TINY).eval()
    save_file(model.state_dict(), tmp_path / "film.safetensors")
    torch.manual_seed(4)
    again = FILM(TINY).eval()
    again.load_state_dict(load_file(tmp_path / "film.safetensors"))
    a, b, t = torch.rand(2, 3, 16, 16), torch.rand(2, 3, 16, 16), torch.tensor([0.25, 0.75])
    assert torch.equal(model(a, b, t), again(a, b, t))


def test_full_size_has_films_parameter_count():
    with torch.device("meta"):  # FILM's published size without allocating it
        model = FILM(FilmConfig(**FULL))
    assert 34.0e6 < sum(p.numel() for p in model.parameters()) < 35.0e6


def test_bad_sizes_are_refused_by_the_config():
    with pytest.raises(ConfigError, match="specialized_levels \\+ 1 = 3"):
        FilmConfig(specialized_levels=2, flow_convs=[1], flow_filters=[8])
    with pytest.raises(ConfigError, match="fusion_pyramid_levels"):
        FilmConfig(pyramid_levels=3, fusion_pyramid_levels=4)
