"""Config of the ``rollout`` stage (section ``rollout``).
"""

from __future__ import annotations

from dataclasses import dataclass

from kw.config import check


@dataclass
class RolloutConfig:
    """Rollout of the held-out episodes (section ``rollout``)."""

    max_episodes: int = 0  # 0: every held-out episode
    batch_size: int = 8
    num_inference_steps: int = 20  # diffusion sampling steps (CogVideoX default: 50)
    guidance_scale: float = 2.0  # classifier-free guidance (1 = none)
    # in-between frames FILM warps and fuses at once (and key frames / pairs it encodes / flows at once): bounds its
    # activation memory (lower it at full resolution if the GPU runs out)
    interp_chunk: int = 64
    warmup_batches: int = 1  # excluded from timing (paper Table 1: warm-up excluded)
    seed: int = 0

    def __post_init__(self) -> None:
        check(self.max_episodes >= 0, "rollout.max_episodes", self.max_episodes, "must be >= 0 (0 = all)")
        check(self.batch_size >= 1, "rollout.batch_size", self.batch_size, "must be >= 1")
        check(self.num_inference_steps >= 1, "rollout.num_inference_steps", self.num_inference_steps, "must be >= 1")
        check(self.interp_chunk >= 1, "rollout.interp_chunk", self.interp_chunk, "must be >= 1")
        check(self.guidance_scale >= 1, "rollout.guidance_scale", self.guidance_scale, "must be >= 1")
        check(self.warmup_batches >= 0, "rollout.warmup_batches", self.warmup_batches,
               "must be >= 0")
