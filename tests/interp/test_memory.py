"""kw.interp.memory: FILM's counted memory per episode, and the chunk that fits a budget."""

from __future__ import annotations

import pytest

from kw.interp.config import FilmConfig
from kw.interp.memory import count_film

SMALL = FilmConfig(
    pyramid_levels=3,
    fusion_pyramid_levels=2,
    specialized_levels=1,
    sub_levels=2,
    filters=8,
    flow_convs=[2, 2],
    flow_filters=[8, 16],
)


@pytest.fixture(scope="module")
def cost():
    return count_film(SMALL, 64, 96)


def test_each_part_counts_its_work_and_the_peak_grows_with_key_frames_and_chunk(cost):
    assert all(cost.flops[p] > 0 and cost.working[p] > 0 for p in ("encode", "flows", "synthesize"))
    assert cost.encoding >= cost.fusion_encoding > 0 and cost.flows > 0 and cost.weights > 0
    assert cost.peak(17, 8) < cost.peak(17, 16) < cost.peak(33, 16)


def test_the_held_bytes_are_those_of_real_tensors(cost):
    import torch

    from kw.interp.film import FILM

    film = FILM(SMALL).eval()
    with torch.no_grad():
        encoded = film.encode(film.pad(torch.zeros(1, 3, 64, 96))[0])
        flows = film.pair_flows(encoded, encoded)
    nbytes = lambda tensors: sum(t.numel() * t.element_size() for t in tensors)  # noqa: E731
    assert cost.encoding == nbytes(encoded.pyramid + encoded.features)
    assert cost.flows == nbytes(flows.to_first + flows.to_second)
    assert cost.weights == nbytes(list(film.parameters()) + list(film.buffers()))


def test_the_chunk_is_the_largest_power_of_two_that_fits(cost):
    budget = cost.peak(17, 8) + 1
    assert cost.chunk_for(17, budget) == 8
    assert cost.chunk_for(17, 10**15) == 64 and cost.chunk_for(17, 10**15, largest=16) == 16
    assert cost.chunk_for(17, 0) == 1 and cost.peak(17, 1) > 0
