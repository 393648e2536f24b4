"""Config of the ``rollout`` stage (section ``rollout``)."""

from __future__ import annotations

from dataclasses import dataclass

from kw.config import check


DTYPES = ("float32", "bfloat16", "float16")


@dataclass
class RolloutConfig:
    """Rollout of the held-out episodes (section ``rollout``)."""

    max_episodes: int = 0  # 0: every held-out episode
    batch_size: int = 8
    num_inference_steps: int = 20  # diffusion sampling steps (CogVideoX default: 50)
    guidance_scale: float = 2.0  # classifier-free guidance (1 = none)
    # guidance on the first frame (kw.generator.model.ImageGuided): 1 = none; below 1 leans on the instruction alone,
    # which needs a generator trained with image_dropout > 0
    image_guidance: float = 1.0
    # in-between frames FILM warps and fuses at once (and key frames / pairs it encodes / flows at once): bounds its
    # activation memory (lower it at full resolution if the GPU runs out)
    interp_chunk: int = 64
    # GPU memory FILM may use, in GB (0: interp_chunk as set): the chunk is then the largest power of 2 up to
    # interp_chunk whose counted peak fits (kw.interp.memory); the full profile sizes it for a 40 GB A800
    memory_gb: float = 0.0
    dtype: str = "float32"  # the models' dtype at rollout; bfloat16 for CogVideoX1.5 (fp32 doubles weights and time)
    vae_tiling: bool = False  # tiled + sliced VAE decode (CogVideoX's VAE): untiled, 768x1360 needs ~48 GB
    # keep the text encoder in host memory and run it there: T5-XXL's 9.6 GB (bf16) leave the GPU, at the cost of
    # encoding each batch's prompts on the CPU (once per batch, not per sampling step)
    text_encoder_on_cpu: bool = False
    warmup_batches: int = 1  # excluded from timing (paper Table 1: warm-up excluded)
    seed: int = 0

    def __post_init__(self) -> None:
        check(self.max_episodes >= 0, "rollout.max_episodes", self.max_episodes, "must be >= 0 (0 = all)")
        check(self.batch_size >= 1, "rollout.batch_size", self.batch_size, "must be >= 1")
        check(self.num_inference_steps >= 1, "rollout.num_inference_steps", self.num_inference_steps, "must be >= 1")
        check(self.interp_chunk >= 1, "rollout.interp_chunk", self.interp_chunk, "must be >= 1")
        check(self.memory_gb >= 0, "rollout.memory_gb", self.memory_gb, "must be >= 0 (0: interp_chunk as set)")
        check(self.dtype in DTYPES, "rollout.dtype", self.dtype, f"expected one of {DTYPES}")
        check(self.guidance_scale >= 1, "rollout.guidance_scale", self.guidance_scale, "must be >= 1")
        check(self.image_guidance >= 0, "rollout.image_guidance", self.image_guidance, "must be >= 0 (1: none)")
        check(self.warmup_batches >= 0, "rollout.warmup_batches", self.warmup_batches, "must be >= 0")

    @property
    def torch_dtype(self):
        import torch

        return getattr(torch, self.dtype)
