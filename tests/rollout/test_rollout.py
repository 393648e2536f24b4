"""Rollout assembly: any predicted gaps give exactly 81 frames with the key frames where the gaps put them, and
capped runs cover every suite."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from kw.gaps.model import normalise_gaps
from kw.interp.config import FilmConfig
from kw.interp.film import FILM
from kw.rollout.config import RolloutConfig
from kw.rollout.pipeline import KeyWorld
from kw.rollout.rollout import select_episodes

torch.manual_seed(0)
FILM_TOY = FILM(
    FilmConfig(
        pyramid_levels=2,
        fusion_pyramid_levels=2,
        specialized_levels=1,
        sub_levels=1,
        filters=4,
        flow_convs=[1, 1],
        flow_filters=[4, 4],
    )
).eval()
MODELS = KeyWorld(pipeline=None, text=None, gap=None, film=FILM_TOY, device=torch.device("cpu"))


@given(k=st.sampled_from([9, 17, 33]), raw=st.lists(st.floats(0, 50), min_size=32, max_size=32), seed=st.integers(0, 9))
@settings(max_examples=15, deadline=None)
def test_any_gaps_give_exactly_81_frames_with_key_frames_in_place(k, raw, seed):
    gaps = np.stack([normalise_gaps(np.array(raw[: k - 1]), 80)])
    keyframes = torch.rand(1, k, 3, 8, 8, generator=torch.Generator().manual_seed(seed)) * 2 - 1
    video = MODELS.fill(keyframes, gaps)
    assert video.shape == (1, 81, 3, 8, 8)
    positions = np.concatenate([[0], np.cumsum(gaps[0])])
    assert positions[-1] == 80
    assert torch.equal(video[0, positions], keyframes[0])
    assert torch.isfinite(video).all() and video.abs().max() <= 1


def test_capped_rollouts_take_episodes_from_every_suite_in_turn():
    suites = ["a"] * 5 + ["b"] * 2 + ["c"] * 5
    assert select_episodes(suites, RolloutConfig(max_episodes=4)) == [0, 1, 5, 7]
    assert select_episodes(suites, RolloutConfig(max_episodes=0)) == list(range(12))
    assert select_episodes(suites, RolloutConfig(max_episodes=7)) == [0, 1, 2, 5, 6, 7, 8]


def test_film_chunk_is_the_configured_one_or_the_largest_that_fits_memory_gb():
    import torch

    from kw.errors import InputError
    from kw.interp.config import FilmConfig
    from kw.interp.memory import count_film
    from kw.rollout.config import RolloutConfig

    film_cfg = FilmConfig(
        pyramid_levels=3,
        fusion_pyramid_levels=2,
        specialized_levels=1,
        sub_levels=2,
        filters=8,
        flow_convs=[2, 2],
        flow_filters=[8, 16],
    )
    models = KeyWorld(None, None, None, None, torch.device("cpu"), film_cfg)
    assert models.film_chunk(RolloutConfig(interp_chunk=12), 17, 64, 96) == 12  # no budget: as configured
    cost = count_film(film_cfg, 64, 96)
    budget_gb = (cost.peak(17, 4) + cost.peak(17, 8)) / 2 / 1e9  # fits 4 at a time, not 8
    assert models.film_chunk(RolloutConfig(memory_gb=budget_gb), 17, 64, 96) == 4
    with pytest.raises(InputError, match=r"rollout.memory_gb=1e-06: FILM needs .* GB for K=17 at 64x96"):
        models.film_chunk(RolloutConfig(memory_gb=1e-6), 17, 64, 96)
    # the other models' weights stay on the device while FILM runs: the budget left for FILM shrinks by them
    budget = cost.peak(17, 8) + 1000
    assert models.film_chunk(RolloutConfig(memory_gb=budget / 1e9), 17, 64, 96) == 8
    transformer = torch.nn.Linear(100, 100)  # 40,400 bytes of fp32 weights
    resident = KeyWorld(
        SimpleNamespace(transformer=transformer, vae=None), None, None, None, torch.device("cpu"), film_cfg
    )
    assert resident.resident_weight_bytes() == 40_400
    assert resident.film_chunk(RolloutConfig(memory_gb=budget / 1e9), 17, 64, 96) == 4
