"""The optimisation settings every training stage shares (its ``loop`` sub-section).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check


OPTIMIZERS = ("adamw", "adam")


PRECISIONS = ("no", "fp16", "bf16")


@dataclass
class LoopConfig:
    """Optimisation settings shared by every training stage (each stage's ``loop`` sub-section)."""

    steps: int = 100  # optimizer updates
    batch_size: int = 8  # global batch per update (all processes, before accumulation)
    grad_accum: int = 1  # micro-batches per update
    optimizer: str = "adamw"
    lr: float = 1e-4
    weight_decay: float = 0.0
    betas: List[float] = field(default_factory=lambda: [0.9, 0.999])
    max_grad_norm: float = 1.0  # 0 disables clipping
    mixed_precision: str = "no"  # no | fp16 | bf16 (accelerate)
    checkpoint_every: int = 50  # steps; 0 = only at the end
    keep_checkpoints: int = 2
    log_every: int = 10  # steps between loss-log rows
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "grad_accum", "log_every"):
            check(getattr(self, name) >= 1, f"loop.{name}", getattr(self, name), "must be >= 1")
        check(self.optimizer in OPTIMIZERS, "loop.optimizer", self.optimizer, f"expected one of {OPTIMIZERS}")
        check(self.lr > 0, "loop.lr", self.lr, "must be > 0")
        check(len(self.betas) == 2 and all(0 <= b < 1 for b in self.betas), "loop.betas", self.betas,
               "expected two numbers in [0, 1)")
        check(self.mixed_precision in PRECISIONS, "loop.mixed_precision", self.mixed_precision,
               f"expected one of {PRECISIONS}")
        check(self.checkpoint_every >= 0 and self.keep_checkpoints >= 1, "loop.checkpoint_every",
               self.checkpoint_every, "must be >= 0 (with keep_checkpoints >= 1)")
