"""Config of the ``train_interp`` stage: FILM's size and its training loop."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.training.config import LoopConfig
from kw.weights import check_param_path


@dataclass
class FilmConfig:
    """FILM interpolator size (``train_interp.model``); defaults are a tiny one, ``full`` sets FILM's.
    ``weights``: a safetensors file with this module's parameter names (e.g. converted from FILM's release)."""

    weights: str = ""
    pyramid_levels: int = 4
    fusion_pyramid_levels: int = 4
    specialized_levels: int = 2
    sub_levels: int = 3
    filters: int = 16
    flow_convs: List[int] = field(default_factory=lambda: [2, 2, 2])
    flow_filters: List[int] = field(default_factory=lambda: [16, 32, 32])
    ssim_weight: float = 0.2
    # The network's own image range. The interface is always [-1, 1]; with unit_range the network computes on
    # (x + 1) / 2 and its output y is returned as 2 y - 1, as the published FILM checkpoints expect ([0, 1], padded
    # with 0: the same pixels as padding with -1 here). full sets it, so that converted weights see their own range.
    unit_range: bool = False

    def __post_init__(self) -> None:
        check_param_path("model.weights", self.weights, "file")
        check(self.pyramid_levels >= 2, "model.pyramid_levels", self.pyramid_levels, "must be >= 2")
        check(
            1 <= self.fusion_pyramid_levels <= self.pyramid_levels,
            "model.fusion_pyramid_levels",
            self.fusion_pyramid_levels,
            f"must be in [1, pyramid_levels={self.pyramid_levels}]",
        )
        check(
            1 <= self.specialized_levels < self.pyramid_levels,
            "model.specialized_levels",
            self.specialized_levels,
            f"must be in [1, pyramid_levels={self.pyramid_levels})",
        )
        check(
            1 <= self.sub_levels <= self.pyramid_levels,
            "model.sub_levels",
            self.sub_levels,
            f"must be in [1, pyramid_levels={self.pyramid_levels}]",
        )
        check(
            len(self.flow_convs) == len(self.flow_filters) == self.specialized_levels + 1,
            "model.flow_filters",
            self.flow_filters,
            f"flow_convs and flow_filters need specialized_levels + 1 = "
            f"{self.specialized_levels + 1} entries (the last is shared by coarser levels)",
        )
        check(self.filters >= 1 and min(self.flow_filters) >= 2, "model.filters", self.filters, "must be >= 1")


@dataclass
class TrainInterpConfig:
    """FILM training (section ``train_interp``)."""

    model: FilmConfig = field(default_factory=FilmConfig)
    # paper: Adam, lr 5e-5 (fine-tuning FILM); from scratch here, so higher
    loop: LoopConfig = field(
        default_factory=lambda: LoopConfig(steps=500, batch_size=8, optimizer="adam", lr=5e-4, checkpoint_every=100)
    )
