"""FILM interpolator: warping, shapes, any number of in-between frames, the encode-once inference path equal to the
per-frame forward, learning, save/load, FILM's full size."""

import pytest
import torch
from hypothesis import given, settings, strategies as st
from safetensors.torch import load_file, save_file

from kw.config import ConfigError
from kw.interp.config import FilmConfig
from kw.interp.film import FILM, film_loss, interpolate, interpolate_pairs, ssim_loss, warp

TINY = FilmConfig(
    pyramid_levels=3,
    fusion_pyramid_levels=3,
    specialized_levels=1,
    sub_levels=2,
    filters=8,
    flow_convs=[1, 1],
    flow_filters=[8, 8],
)
torch.manual_seed(0)
MODEL_TINY = FILM(TINY).eval()
FULL = dict(
    pyramid_levels=7,
    fusion_pyramid_levels=5,
    specialized_levels=3,
    sub_levels=4,
    filters=64,
    flow_convs=[3, 3, 3, 3],
    flow_filters=[32, 64, 128, 256],
)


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
    with pytest.raises(ValueError, match="divisible by 4"):  # encode() itself takes padded images only
        model.encode(torch.zeros(1, 3, 18, 16))


def test_full_pyramid_depth_runs_at_a_size_that_is_not_a_multiple_of_64():
    """768x1360 (the paper's) is not a multiple of 64 = 2 ** (7 - 1): inputs are padded and outputs cropped."""
    torch.manual_seed(0)
    model = FILM(FilmConfig(**{**FULL, "filters": 2, "flow_filters": [2, 2, 2, 2], "flow_convs": [1, 1, 1, 1]})).eval()
    images = torch.rand(3, 3, 72, 100) * 2 - 1
    padded, crop = model.pad(images)
    assert padded.shape[-2:] == (128, 128) and crop == (28, 14, 72, 100)
    assert torch.equal(padded[..., 28:100, 14:114], images) and padded[..., :28, :].eq(-1).all()
    with torch.no_grad():
        one = model(images[:2], images[1:], torch.tensor([0.3, 0.6]))
    cached = interpolate_pairs(model, images, torch.tensor([[0, 1], [1, 2]]), torch.tensor([0.3, 0.6]))
    assert one.shape == cached.shape == (2, 3, 72, 100)
    assert torch.allclose(one.clamp(-1, 1), cached, atol=1e-5)


def test_a_few_steps_reduce_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    model = FILM(TINY)
    base = torch.rand(4, 3, 16, 16) * 2 - 1
    batch = {
        "first": base,
        "second": torch.roll(base, 2, dims=-1),
        "middle": torch.roll(base, 1, dims=-1),
        "t": torch.full((4,), 0.5),
    }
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


@given(n=st.integers(2, 5), m=st.integers(0, 12), chunk=st.integers(1, 7), seed=st.integers(0, 99))
@settings(max_examples=20, deadline=None)
def test_encoding_once_and_flowing_once_equals_the_per_frame_forward(n, m, chunk, seed):
    gen = torch.Generator().manual_seed(seed)
    images = torch.rand(n, 3, 16, 16, generator=gen) * 2 - 1
    pairs = torch.randint(0, n, (m, 2), generator=gen)
    times = torch.rand(m, generator=gen) * 0.98 + 0.01
    cached = interpolate_pairs(MODEL_TINY, images, pairs, times, chunk)
    per_frame = MODEL_TINY(images[pairs[:, 0]], images[pairs[:, 1]], times).clamp(-1, 1) if m else cached
    assert cached.shape == (m, 3, 16, 16)
    assert torch.allclose(cached, per_frame, atol=1e-5), float((cached - per_frame).abs().max())


def test_interpolate_pairs_encodes_each_image_once_and_flows_each_pair_once(monkeypatch):
    calls = {"encode": 0, "pair_flows": 0}
    for name in calls:
        original = getattr(FILM, name)

        def counted(self, *args, _original=original, _name=name):
            calls[_name] += args[0].shape[0] if _name == "encode" else args[0].pyramid[0].shape[0]
            return _original(self, *args)

        monkeypatch.setattr(FILM, name, counted)
    images = torch.rand(4, 3, 16, 16) * 2 - 1
    pairs = torch.tensor([[0, 1]] * 5 + [[1, 2]] * 3 + [[2, 3]] * 4)  # 3 pairs, 12 in-between frames
    interpolate_pairs(MODEL_TINY, images, pairs, torch.rand(12), chunk=5)
    assert calls == {"encode": 4, "pair_flows": 3}


def test_unit_range_runs_the_network_on_0_1_images_and_answers_in_minus_1_1():
    """What the published checkpoints need (kw.tools.convert_film): the same weights, the network sees (x + 1) / 2
    and its output y comes back as 2 y - 1; padding with -1 outside is padding with 0 inside, as FILM pads."""
    import dataclasses

    torch.manual_seed(0)
    signed = FILM(TINY).eval()
    unit = FILM(dataclasses.replace(TINY, unit_range=True)).eval()
    unit.load_state_dict(signed.state_dict())
    a, b = torch.rand(2, 2, 3, 20, 24) * 2 - 1  # a multiple of the pyramid side (4): no padding; 19 x 22 below is
    t = torch.tensor([0.25, 0.5])
    with torch.no_grad():
        expected = signed((a + 1) / 2, (b + 1) / 2, t) * 2 - 1
        assert torch.allclose(unit(a, b, t), expected, atol=1e-6)
        a, b = a[..., :19, :22], b[..., :19, :22]  # padded: with -1 outside = 0 inside
        inner_a, crop = signed.pad((a + 1) / 2)
        inner_b, _ = signed.pad((b + 1) / 2)
        zero_padded_a = torch.where(inner_a == -1, torch.zeros_like(inner_a), inner_a)
        zero_padded_b = torch.where(inner_b == -1, torch.zeros_like(inner_b), inner_b)
        enc0, enc1 = signed.encode(zero_padded_a), signed.encode(zero_padded_b)
        top, left, h, w = crop
        manual = signed.synthesize(enc0, enc1, signed.pair_flows(enc0, enc1), t)[..., top : top + h, left : left + w]
        assert torch.allclose(unit(a, b, t), manual * 2 - 1, atol=1e-6)
        assert not torch.allclose(unit(a, b, t), signed(a, b, t), atol=1e-3)  # the flag does change the network
