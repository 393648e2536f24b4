"""FILM's memory when it fills an episode, counted on fake tensors (:mod:`kw.counting`), and the largest
chunk that fits a budget: what ``rollout.memory_gb`` turns into ``interp_chunk``.

:func:`kw.interp.film.interpolate_pairs` encodes every key frame once (``encode``), computes each consecutive pair's
flows once (``flows``) and warps and fuses the in-between frames (``synthesize``), ``chunk`` items a call; the
encodings of all K key frames and the flows of all K - 1 pairs are held until the episode is filled. So the peak of
one episode is the weights + the held encodings and flows + one chunk's working activations, each term counted
once per item here (at chunks of 1 and 2: their difference is one item's working set) and then scaled.
Frames are the rollout's size (padded to FILM's multiple inside); bytes in the model's dtype.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import torch

from kw.interp.config import FilmConfig
from kw.counting import count, fake_tensors

PARTS = ("encode", "flows", "synthesize")


def _nbytes(tensors) -> int:
    return sum(t.numel() * t.element_size() for t in tensors)


@dataclass(frozen=True)
class FilmCost:
    """Per item: FLOPs of ``encode`` (a key frame), ``flows`` (a pair) and ``synthesize`` (an in-between frame), and
    each part's working activations; the bytes held between parts (a key frame's encoding, all levels and the fusion
    levels; a pair's flows); the weights."""

    flops: Dict[str, float]
    working: Dict[str, float]
    encoding: int
    fusion_encoding: int
    flows: int
    weights: int

    def peak(self, k: int, chunk: int) -> int:
        """Bytes at the peak of filling one episode of K key frames, ``chunk`` items at a time."""
        encode = k * self.encoding + chunk * self.working["encode"]
        flows = k * self.encoding + (k - 1) * self.flows + chunk * self.working["flows"]
        synthesize = k * self.fusion_encoding + (k - 1) * self.flows + chunk * self.working["synthesize"]
        return int(self.weights + max(encode, flows, synthesize))

    def chunk_for(self, k: int, budget: int, largest: int = 64) -> int:
        """The largest chunk (a power of 2 up to ``largest``) whose :meth:`peak` fits ``budget`` bytes; 1 if none
        does (the budget is then too small for this frame size: the caller says so)."""
        chunk = largest
        while chunk > 1 and self.peak(k, chunk) > budget:
            chunk //= 2
        return chunk


def count_film(cfg: FilmConfig, height: int, width: int, dtype: torch.dtype = torch.float32) -> FilmCost:
    """:class:`FilmCost` of a FILM built from ``cfg`` (random weights: cost does not depend on them) on
    ``height x width`` frames."""
    from kw.interp.film import FILM

    counted = {}
    with fake_tensors(dtype):
        film = FILM(cfg).eval()
        for n in (1, 2):
            images, _ = film.pad(torch.randn(n, 3, height, width))
            with torch.no_grad():
                a = film.encode(images)
                flows = film.pair_flows(a, a)
                fused = a.select(torch.arange(n), cfg.fusion_pyramid_levels)
            t = torch.full((n,), 0.5)
            counted[n] = {
                "encode": count(lambda: film.encode(images), [film]),
                "flows": count(lambda: film.pair_flows(a, a), [film]),
                "synthesize": count(lambda: film.synthesize(fused, fused, flows, t), [film]),
            }
        sizes = dict(
            encoding=_nbytes(a.pyramid + a.features) // 2,
            fusion_encoding=_nbytes(fused.pyramid + fused.features) // 2,
            flows=_nbytes(flows.to_first + flows.to_second) // 2,
        )
    one, two = counted[1], counted[2]
    return FilmCost(
        flops={p: float(one[p].flops) for p in PARTS},
        working={p: float(two[p].activations - one[p].activations) for p in PARTS},
        weights=one["encode"].weights,
        **sizes,
    )
