"""Config of the ``train_gap`` stage: the gap estimator's shape and its training loop."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.training.config import LoopConfig
from kw.weights import check_param_path


@dataclass
class GapModelConfig:
    """``weights``: a local folder with a transformers ResNet (``config.json`` + weights) to start from; empty ->
    a ResNet built from ``hidden_sizes``/``depths``/``layer_type`` with random weights."""

    weights: str = ""
    embedding_size: int = 16
    hidden_sizes: List[int] = field(default_factory=lambda: [16, 32, 64])
    depths: List[int] = field(default_factory=lambda: [1, 1, 1])
    layer_type: str = "basic"  # basic (ResNet-18/34 blocks) | bottleneck (ResNet-50)
    head_width: int = 128
    # What the encoder sees. input_size: the frames' short side is resized to it (bilinear, antialiased; the aspect
    # kept, the ResNet pools any size); 0 = the frames as prepared. normalise: imagenet = [-1, 1] -> [0, 1] -> ImageNet
    # mean/std, the input statistics a pretrained ResNet-50 was trained on; none = [-1, 1] as prepared.
    input_size: int = 0
    normalise: str = "none"

    def __post_init__(self) -> None:
        check_param_path("model.weights", self.weights, "folder")
        check(
            self.layer_type in ("basic", "bottleneck"),
            "model.layer_type",
            self.layer_type,
            "expected basic or bottleneck",
        )
        check(
            len(self.hidden_sizes) == len(self.depths) > 0,
            "model.hidden_sizes",
            self.hidden_sizes,
            f"needs one entry per stage of depths {self.depths}",
        )
        check(
            min(self.hidden_sizes, default=1) >= 1 and min(self.depths, default=1) >= 1,
            "model.hidden_sizes",
            self.hidden_sizes,
            f"every stage's width and depth ({self.depths}) must be >= 1",
        )
        check(
            self.embedding_size >= 1 and self.head_width >= 1,
            "model.head_width",
            self.head_width,
            f"must be >= 1, as must model.embedding_size ({self.embedding_size})",
        )
        check(
            self.input_size == 0 or self.input_size >= 32,
            "model.input_size",
            self.input_size,
            "must be 0 (as prepared) or >= 32",
        )
        check(self.normalise in ("none", "imagenet"), "model.normalise", self.normalise, "expected none or imagenet")


@dataclass
class TrainGapConfig:
    """Gap estimator training (section ``train_gap``)."""

    model: GapModelConfig = field(default_factory=GapModelConfig)
    # paper: Adam, lr 3e-4, batch 8
    loop: LoopConfig = field(
        default_factory=lambda: LoopConfig(steps=1500, batch_size=32, optimizer="adam", lr=3e-4, checkpoint_every=100)
    )
