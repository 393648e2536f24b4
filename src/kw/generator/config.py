"""Configs of the generator's stages: ``train_vae`` (the video VAE) and ``train_generator`` (the
CogVideoX image-to-video transformer on key-frame clips).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.training.config import LoopConfig
from kw.weights import check_param_path


@dataclass
class VaeConfig:
    """CogVideoX's 3D VAE (``AutoencoderKLCogVideoX``). ``pretrained``: a local CogVideoX checkpoint folder whose
    ``vae/`` is used frozen (full); empty -> a small VAE of the same class, trained by ``train_vae`` (tiny)."""

    pretrained: str = ""
    block_out_channels: List[int] = field(default_factory=lambda: [8, 16, 16, 32])
    latent_channels: int = 4
    layers_per_block: int = 1
    norm_num_groups: int = 4
    kl_weight: float = 1e-6
    # Frames per training clip: 1 + 8n (time is compressed by 4, and diffusers decodes latents in pairs after
    # the first, so only 1 + 8n frames round-trip). The VAE is causal in time: the first latent frame encodes
    # the first frame alone, so single-image encoding (the I2V conditioning) is trained too.
    clip_frames: int = 9

    def __post_init__(self) -> None:
        check_param_path("model.pretrained", self.pretrained)
        check((self.clip_frames - 1) % 8 == 0 and self.clip_frames >= 1, "model.clip_frames", self.clip_frames,
               "must be 1 + 8n (what CogVideoX's VAE reconstructs exactly)")
        check(len(self.block_out_channels) >= 3, "model.block_out_channels", self.block_out_channels,
               "needs at least 3 blocks (two downsamplers compress time by 4, as the pipeline assumes)")
        check(all(c % self.norm_num_groups == 0 for c in self.block_out_channels), "model.norm_num_groups",
               self.norm_num_groups, f"must divide every block_out_channels {self.block_out_channels}")


@dataclass
class TrainVaeConfig:
    """Tiny VAE training (section ``train_vae``); with ``model.pretrained`` set the stage only records it."""

    model: VaeConfig = field(default_factory=VaeConfig)
    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=500, batch_size=4, lr=1e-3))


@dataclass
class GeneratorConfig:
    """Key-frame generator: ``CogVideoXTransformer3DModel`` for image-to-video (``train_generator.model``).

    ``pretrained``: a local CogVideoX(1.5)-I2V folder in diffusers layout (``transformer/``, ``vae/``,
    ``text_encoder/``, ``tokenizer/``, ``scheduler/``): its transformer is fine-tuned (full). Empty -> a transformer
    of the shape below with random weights (tiny). ``patch_size_t`` 0 means none (CogVideoX 1.0); 2 is 1.5's."""

    pretrained: str = ""
    text_encoder: str = "minilm"  # minilm (tiny) | t5 (from pretrained)
    max_text_tokens: int = 32
    num_attention_heads: int = 4
    attention_head_dim: int = 32
    num_layers: int = 4
    time_embed_dim: int = 64
    patch_size: int = 2
    patch_size_t: int = 0
    ofs_embedding: bool = False  # CogVideoX1.5-I2V's offset embedding (width time_embed_dim; the pipeline passes 2)
    text_dropout: float = 0.1  # prompts replaced by the empty prompt (enables classifier-free guidance)
    image_noise_mean: float = -3.0  # log-sigma of the noise added to the conditioning frame (CogVideoX I2V SFT)
    image_noise_std: float = 0.5
    gradient_checkpointing: bool = False

    def __post_init__(self) -> None:
        check_param_path("model.pretrained", self.pretrained)
        check(self.text_encoder in ("minilm", "t5"), "model.text_encoder", self.text_encoder,
               "expected minilm or t5")
        check(self.patch_size_t in (0, 1, 2), "model.patch_size_t", self.patch_size_t, "expected 0 (none), 1 or 2")
        check(0 <= self.text_dropout < 1, "model.text_dropout", self.text_dropout, "must be in [0, 1)")
        check(self.attention_head_dim % 16 == 0, "model.attention_head_dim", self.attention_head_dim,
               "must be a multiple of 16 (3D rotary embeddings split it 2:3:3 into even parts)")


@dataclass
class TrainGeneratorConfig:
    """Key-frame generator fine-tuning (section ``train_generator``)."""

    model: GeneratorConfig = field(default_factory=GeneratorConfig)
    # paper: AdamW, lr 2e-5, batch 1 (fine-tuning 5B); from scratch here, so higher
    loop: LoopConfig = field(default_factory=lambda: LoopConfig(steps=4500, batch_size=8, lr=5e-4, weight_decay=1e-4,
                                                                betas=[0.9, 0.95], checkpoint_every=250))
    # Where the clips' VAE latents are kept while training (kw.latent_cache): memory (small runs) or disk (an
    # HDF5 file beside the checkpoints, read per sample: a full-size training set never sits in memory).
    latent_cache: str = "memory"

    def __post_init__(self) -> None:
        check(self.latent_cache in ("memory", "disk"), "latent_cache", self.latent_cache, "expected memory or disk")
