"""The optimisation settings every training stage shares (its ``loop`` sub-section).

How long to train is ``steps`` (optimizer updates) or ``epochs`` (passes over the stage's training samples, as the
paper's appendix gives them), one of the two, the other 0. With epochs, the steps follow from the dataset of the
run: ``ceil(epochs * samples / batch_size)`` (:meth:`LoopConfig.steps_for`), so they change with the data and the
key-frame budget. What a sample is belongs to each stage: a key-frame clip per episode for the generator and the
VAE, a key-frame pair for the gap estimator and FILM.

The learning rate is ``lr`` throughout, or, with ``lr_decay_steps`` > 0, ``lr`` until the last ``lr_decay_steps``
steps, which follow a half cosine down to ``lr_decay_to * lr`` at the last step (a warmup-stable-decay tail). It is a
pure function of the step (:meth:`LoopConfig.lr_at`), so a resumed run needs no scheduler state; a decaying run
reads ``steps``, so its checkpoints resume only a run of the same length (``kw.training.run.fingerprint``).
"""

from __future__ import annotations

import copy
import math
from fractions import Fraction
from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.errors import InputError


OPTIMIZERS = ("adamw", "adam")


PRECISIONS = ("no", "fp16", "bf16")


@dataclass
class LoopConfig:
    """Optimisation settings shared by every training stage (each stage's ``loop`` sub-section)."""

    steps: int = 100  # optimizer updates; 0: derived from epochs
    epochs: float = 0.0  # passes over the training samples (> 0 needs steps: 0); 0: steps as given
    batch_size: int = 8  # global batch per update (all processes, before accumulation)
    grad_accum: int = 1  # micro-batches per update
    workers: int = 0  # DataLoader worker processes building samples (0: the main process); results do not change
    prefetch: int = 2  # micro-batches each worker prepares ahead
    optimizer: str = "adamw"
    lr: float = 1e-4
    lr_decay_steps: int = 0  # the last this many steps decay the lr on a half cosine; 0: constant lr
    lr_decay_to: float = 0.0  # the lr at the last step, as a fraction of lr (with lr_decay_steps > 0)
    weight_decay: float = 0.0
    betas: List[float] = field(default_factory=lambda: [0.9, 0.999])
    max_grad_norm: float = 1.0  # 0 disables clipping
    mixed_precision: str = "no"  # no | fp16 | bf16 (accelerate)
    checkpoint_every: int = 50  # steps; 0 = only at the end
    keep_checkpoints: int = 2
    log_every: int = 10  # steps between loss-log rows
    seed: int = 0

    def __post_init__(self) -> None:
        check(self.workers >= 0, "loop.workers", self.workers, "must be >= 0")
        for name in ("batch_size", "grad_accum", "log_every", "prefetch"):
            check(getattr(self, name) >= 1, f"loop.{name}", getattr(self, name), "must be >= 1")
        check(self.steps >= 0, "loop.steps", self.steps, "must be >= 0 (0: derived from loop.epochs)")
        check(self.epochs >= 0, "loop.epochs", self.epochs, "must be >= 0")
        check(
            self.steps > 0 or self.epochs > 0, "loop.steps", self.steps, "with loop.epochs=0: give one of the two > 0"
        )
        check(
            not (self.steps > 0 and self.epochs > 0),
            "loop.epochs",
            self.epochs,
            f"and loop.steps={self.steps} both given: set one, the other 0",
        )
        check(self.optimizer in OPTIMIZERS, "loop.optimizer", self.optimizer, f"expected one of {OPTIMIZERS}")
        check(self.lr > 0, "loop.lr", self.lr, "must be > 0")
        check(self.lr_decay_steps >= 0, "loop.lr_decay_steps", self.lr_decay_steps, "must be >= 0 (0: constant lr)")
        check(
            self.steps == 0 or self.lr_decay_steps <= self.steps,
            "loop.lr_decay_steps",
            self.lr_decay_steps,
            f"must be at most loop.steps={self.steps}",
        )
        check(0 <= self.lr_decay_to <= 1, "loop.lr_decay_to", self.lr_decay_to, "must be in [0, 1]")
        check(
            len(self.betas) == 2 and all(0 <= b < 1 for b in self.betas),
            "loop.betas",
            self.betas,
            "expected two numbers in [0, 1)",
        )
        check(
            self.mixed_precision in PRECISIONS,
            "loop.mixed_precision",
            self.mixed_precision,
            f"expected one of {PRECISIONS}",
        )
        check(
            self.checkpoint_every >= 0 and self.keep_checkpoints >= 1,
            "loop.checkpoint_every",
            self.checkpoint_every,
            "must be >= 0 (with keep_checkpoints >= 1)",
        )

    def lr_at(self, step: int) -> float:
        """The learning rate of optimizer update ``step`` (1-based) of a run of ``steps`` updates (resolved)."""
        start = self.steps - self.lr_decay_steps  # the last step at the full lr
        if self.lr_decay_steps == 0 or step <= start:
            return self.lr
        progress = min(step - start, self.lr_decay_steps) / self.lr_decay_steps  # (0, 1]: 1 at the last step
        floor = self.lr_decay_to * self.lr
        return floor + (self.lr - floor) * 0.5 * (1 + math.cos(math.pi * progress))

    def steps_for(self, samples: int) -> "LoopConfig":
        """This config with ``steps`` set: as given, or ``ceil(epochs * samples / batch_size)`` (at least 1)."""
        if self.steps:
            return self
        if samples < 1:
            raise InputError(f"loop.epochs={self.epochs}: the training set is empty, so no step count follows")
        resolved = copy.copy(self)  # not dataclasses.replace: steps and epochs both set is what __post_init__ refuses
        # exact arithmetic: ceil(0.7 * 10 / 1) is 7, where floats give 8
        resolved.steps = max(1, math.ceil(Fraction(str(self.epochs)) * samples / self.batch_size))
        if self.lr_decay_steps > resolved.steps:
            raise InputError(
                f"loop.lr_decay_steps={self.lr_decay_steps}: more than the {resolved.steps} steps that "
                f"loop.epochs={self.epochs} gives on {samples} samples"
            )
        return resolved
