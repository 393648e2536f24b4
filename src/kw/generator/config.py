"""Configs of the generator's stages: ``train_vae`` (the video VAE) and ``train_generator`` (the
CogVideoX image-to-video transformer on key-frame clips).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.training.config import LoopConfig
from kw.weights import check_param_path


VAE_KINDS = ("cogvideox", "patch")


@dataclass
class VaeConfig:
    """The video VAE. ``pretrained``: a local CogVideoX checkpoint folder whose ``vae/`` is used frozen (full).
    Empty -> a small VAE trained by ``train_vae``, of ``kind``:

    - ``cogvideox``: CogVideoX's 3D causal VAE (``AutoencoderKLCogVideoX``) with the block sizes below, 4x time
      compression;
    - ``patch``: ``kw.generator.patch_vae.PatchVAE``, a per-frame patch autoencoder started from the training
      frames' PCA (the tiny profile's: why, in ``docs/tiny-settings.md``)."""

    pretrained: str = ""
    kind: str = "cogvideox"
    kl_weight: float = 1e-6
    mse_weight: float = 0.0  # an MSE term beside L1 (PSNR is an MSE)
    # Frames per training clip. cogvideox: 1 + 8n (time is compressed by 4, and diffusers decodes latents in pairs
    # after the first, so only 1 + 8n frames round-trip); the VAE is causal in time, so the first latent frame
    # encodes the first frame alone and single-image encoding (the I2V conditioning) is trained too. patch: any
    # (frames are coded one by one; 1 trains on single frames).
    clip_frames: int = 9
    # cogvideox
    block_out_channels: List[int] = field(default_factory=lambda: [8, 16, 16, 32])
    latent_channels: int = 4
    layers_per_block: int = 1
    norm_num_groups: int = 4
    # patch (its latent width is latent_channels)
    patch_size: int = 4
    hidden_channels: int = 32  # of the residual refiners
    refine_layers: int = 2
    pca_frames: int = 512  # random training frames the PCA start is fitted on

    def __post_init__(self) -> None:
        check_param_path("model.pretrained", self.pretrained, "folder")
        check(self.kind in VAE_KINDS, "model.kind", self.kind, f"expected one of {VAE_KINDS}")
        check(self.clip_frames >= 1, "model.clip_frames", self.clip_frames, "must be >= 1")
        if self.kind == "patch":
            check(
                self.patch_size >= 1 and not self.patch_size & (self.patch_size - 1),
                "model.patch_size",
                self.patch_size,
                "must be a power of 2",
            )
            check(self.pca_frames >= 1, "model.pca_frames", self.pca_frames, "must be >= 1")
            return
        check(
            (self.clip_frames - 1) % 8 == 0,
            "model.clip_frames",
            self.clip_frames,
            "must be 1 + 8n (what CogVideoX's VAE reconstructs exactly)",
        )
        check(
            len(self.block_out_channels) >= 3,
            "model.block_out_channels",
            self.block_out_channels,
            "needs at least 3 blocks (two downsamplers compress time by 4, as the pipeline assumes)",
        )
        check(
            all(c % self.norm_num_groups == 0 for c in self.block_out_channels),
            "model.norm_num_groups",
            self.norm_num_groups,
            f"must divide every block_out_channels {self.block_out_channels}",
        )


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
    # How the conditioning frame's latent reaches the transformer (concatenated on channels): "first" at the first
    # latent frame and zeros after it (CogVideoX I2V, what its checkpoints were trained with), or "repeat"ed at every
    # latent frame (so every frame's tokens see the scene they must change; for models trained from scratch).
    image_conditioning: str = "first"
    # Generate each latent frame as its difference from the conditioning frame's latent (needs "repeat"): the
    # static scene then costs the transformer nothing, and detail it could not carry through its width survives.
    residual: bool = False
    # What the transformer outputs (a new model's scheduler is built with it; a checkpoint's comes with its own):
    # v_prediction (CogVideoX's) or sample (the clean latents, x0). With patches wider than the transformer
    # (patch_size**2 x patch_size_t x latent channels > heads x head_dim) v cannot be carried through it, and x0 can
    # (Li & He 2025, "Back to Basics: Let Denoising Generative Models Denoise").
    prediction_type: str = "v_prediction"
    # The diffusion timesteps training draws from, uniformly in [lo, hi) (CogVideoX's SFT: all 1000). One sampling
    # step from pure noise evaluates the model at t = 999 only; [999, 1000) trains exactly that (the conditional-mean
    # regression), where over all t the loss weight 1 / (1 - alpha_bar) favours nearly clean inputs. Measured on the
    # tiny profile (see its comment): it fits the training episodes better and generalises worse.
    train_timesteps: List[int] = field(default_factory=lambda: [0, 1000])
    # Share of training samples drawn at t = 999 instead (pure noise under zero-SNR: what the first sampling step,
    # and one-step sampling alone, evaluates), so that the level the sampler uses is trained more than 1/1000 of
    # the time.
    pure_noise_share: float = 0.0
    # A convolutional output head at latent resolution (kw.generator.latent_head): 0 keeps diffusers' linear
    # proj_out alone; > 0 adds a head of that many channels, for tokens that carry more numbers than the width.
    head_channels: int = 0
    head_kind: str = "conv"  # conv: 3x3 convolutions per latent frame; token: an MLP per token beside proj_out
    # The prompt's mean token state added to the timestep embedding (kw.generator.latent_head), so that every block's
    # adaptive norms see the instruction (SD3's pooled text), not only the attention over its tokens.
    pooled_text: bool = False
    head_layers: int = 3
    # The conv head's hidden layers scaled and shifted (FiLM) by the pooled prompt and the latent frame's index, so
    # the pathway at the cube's scale can tell which cube the instruction names and how far along the clip a frame is.
    head_film: bool = False
    # Prompt token states standardised on the training prompts (kw.generator.latent_head), so that one changed word
    # moves the transformer's input as much as a changed sentence does.
    text_standardise: bool = False
    # The loss per noise level: "v" weighs x0's error by 1 / (1 - alpha_bar) (CogVideoX's v-loss, 67% of it on
    # t < 50); "x0" weighs every level alike, so the noisy levels a few-step sampler starts from are trained too.
    loss_weighting: str = "v"
    # > 0: each latent's error also weighs 1 + change_weight x (how far it is from the first frame's latent, over its
    # clip's mean distance), so that the few latents where the arm and the object move are not outweighed by the
    # background that stays put (0: every latent alike, as CogVideoX trains)
    change_weight: float = 0.0
    ofs_embedding: bool = False  # CogVideoX1.5-I2V's offset embedding (width time_embed_dim; the pipeline passes 2)
    # > 0: the model written is the exponential moving average of the trained weights (kw.training.loop), which
    # smooths out the noise of small batches drawn at random noise levels
    ema_decay: float = 0.0
    # Dropout inside the transformer's attention and feed-forward layers (diffusers' ``dropout``): a regulariser for a
    # model trained from scratch on a few demos per task (a pretrained checkpoint keeps its own, 0 for CogVideoX).
    dropout: float = 0.0
    text_dropout: float = 0.1  # prompts replaced by the empty prompt (enables classifier-free guidance)
    mirror_augment: bool = False  # also train on every clip mirrored left-right (twice the layouts seen)
    image_noise_mean: float = -3.0  # log-sigma of the noise added to the conditioning frame (CogVideoX I2V SFT)
    image_noise_std: float = 0.5
    condition_noise: float = 0.0  # std of fresh noise on the conditioning latents at every training step (0: none)
    image_dropout: float = 0.0  # clips trained with no conditioning frame (zeros): what the text alone predicts
    text_prior: int = 0  # rank of a text-only latent prior added to the output (kw.generator.latent_head); 0: none
    # > 0: a transport head of that query width (kw.generator.transport): each output latent may copy the first
    # frame's content from another place, so a moved cube is the scene's own cube, not a redrawn mean (0: none)
    transport: int = 0
    # > 0: a scene locator of that many per-pixel maps of the first frame (kw.generator.locator) joins the input, so
    # where the named cube stands is read from its colour, not remembered per demo (0: none); locator_weight weighs
    # its plan loss (the key frames' end-effector positions, linear in the maps' points; 0: the diffusion loss only)
    locator: int = 0
    locator_weight: float = 1.0
    # with a locator: its plan also says where the end effector appears at each key frame, and the generator reads a
    # bump there per latent frame (the true path while training, jittered by path_jitter in [-1, 1] image units)
    path: bool = False
    path_jitter: float = 0.05
    gradient_checkpointing: bool = False
    # LoRA (kw.generator.lora): > 0 freezes the pretrained transformer and trains rank-r adapters on lora_targets
    # (0: full fine-tuning); lora_alpha 0 means alpha = rank (scale 1).
    lora_rank: int = 0
    lora_alpha: float = 0.0
    lora_targets: List[str] = field(default_factory=lambda: ["to_q", "to_k", "to_v", "to_out.0"])
    lora_base_dtype: str = "float32"  # the frozen base's weights under LoRA: bfloat16 halves them (full sets it)

    def __post_init__(self) -> None:
        check_param_path("model.pretrained", self.pretrained, "folder")
        check(self.lora_rank >= 0, "model.lora_rank", self.lora_rank, "must be >= 0 (0: full fine-tuning)")
        check(
            not self.lora_rank or self.pretrained,
            "model.lora_rank",
            self.lora_rank,
            "LoRA adapts a pretrained transformer: set model.pretrained, or lora_rank 0",
        )
        check(
            self.lora_base_dtype in ("float32", "bfloat16", "float16"),
            "model.lora_base_dtype",
            self.lora_base_dtype,
            "expected float32, bfloat16 or float16",
        )
        check(
            self.lora_alpha >= 0 and len(self.lora_targets) > 0,
            "model.lora_alpha",
            self.lora_alpha,
            "must be >= 0, with at least one lora_targets module",
        )
        check(self.text_encoder in ("minilm", "t5"), "model.text_encoder", self.text_encoder, "expected minilm or t5")
        check(self.patch_size_t in (0, 1, 2), "model.patch_size_t", self.patch_size_t, "expected 0 (none), 1 or 2")
        check(
            self.image_conditioning in ("first", "repeat"),
            "model.image_conditioning",
            self.image_conditioning,
            "expected first or repeat",
        )
        check(
            self.prediction_type in ("v_prediction", "sample"),
            "model.prediction_type",
            self.prediction_type,
            "expected v_prediction or sample",
        )
        check(
            not self.residual or self.image_conditioning == "repeat",
            "model.residual",
            self.residual,
            "needs model.image_conditioning=repeat (the residual is taken from the repeated image latent)",
        )
        check(
            len(self.train_timesteps) == 2 and 0 <= self.train_timesteps[0] < self.train_timesteps[1] <= 1000,
            "model.train_timesteps",
            self.train_timesteps,
            "expected [lo, hi] with 0 <= lo < hi <= 1000 (half-open)",
        )
        check(0 <= self.pure_noise_share <= 1, "model.pure_noise_share", self.pure_noise_share, "must be in [0, 1]")
        check(
            self.head_channels >= 0 and self.head_layers >= 2,
            "model.head_channels",
            self.head_channels,
            "must be >= 0, with model.head_layers >= 2",
        )
        check(
            not self.head_film or (self.head_channels and self.head_kind == "conv"),
            "model.head_film",
            self.head_film,
            "conditions the conv head: needs model.head_channels > 0 and model.head_kind=conv",
        )
        check(self.loss_weighting in ("v", "x0"), "model.loss_weighting", self.loss_weighting, "expected v or x0")
        check(self.change_weight >= 0, "model.change_weight", self.change_weight, "must be >= 0")
        check(
            not self.text_standardise or not self.pretrained,
            "model.text_standardise",
            self.text_standardise,
            "a pretrained CogVideoX transformer reads raw T5 states: set model.text_standardise=false",
        )
        check(self.head_kind in ("conv", "token"), "model.head_kind", self.head_kind, "expected conv or token")
        check(
            not self.head_channels or not self.pretrained,
            "model.head_channels",
            self.head_channels,
            "a pretrained CogVideoX transformer has no latent head: set model.head_channels=0",
        )
        check(
            not self.pooled_text or not self.pretrained,
            "model.pooled_text",
            self.pooled_text,
            "a pretrained CogVideoX transformer has no pooled-text input: set model.pooled_text=false",
        )
        check(0 <= self.ema_decay < 1, "model.ema_decay", self.ema_decay, "must be in [0, 1) (0: no moving average)")
        check(0 <= self.dropout < 1, "model.dropout", self.dropout, "must be in [0, 1)")
        check(
            not self.dropout or not self.pretrained,
            "model.dropout",
            self.dropout,
            "a pretrained CogVideoX transformer keeps its own dropout: set model.dropout=0",
        )
        check(0 <= self.text_dropout < 1, "model.text_dropout", self.text_dropout, "must be in [0, 1)")
        check(self.condition_noise >= 0, "model.condition_noise", self.condition_noise, "must be >= 0 (0: none)")
        check(0 <= self.image_dropout < 1, "model.image_dropout", self.image_dropout, "must be in [0, 1)")
        check(self.text_prior >= 0, "model.text_prior", self.text_prior, "must be >= 0 (0: none)")
        check(
            not (self.text_prior and self.pretrained),
            "model.text_prior",
            self.text_prior,
            "is for a transformer trained from scratch; set it to 0 with a pretrained checkpoint",
        )
        check(self.transport >= 0, "model.transport", self.transport, "must be >= 0 (0: none)")
        check(self.locator >= 0, "model.locator", self.locator, "must be >= 0 (0: none)")
        check(self.locator_weight >= 0, "model.locator_weight", self.locator_weight, "must be >= 0")
        check(not self.path or self.locator, "model.path", self.path, "needs model.locator > 0 (its plan is the path)")
        check(self.path_jitter >= 0, "model.path_jitter", self.path_jitter, "must be >= 0")
        check(
            not (self.locator and (self.pretrained or self.mirror_augment)),
            "model.locator",
            self.locator,
            "needs a transformer of ours (no pretrained) and unmirrored clips (a mirror moves the end effector)",
        )
        check(
            not (self.transport and self.pretrained),
            "model.transport",
            self.transport,
            "is for a transformer trained from scratch; set it to 0 with a pretrained checkpoint",
        )
        check(
            self.attention_head_dim >= 16 and self.attention_head_dim % 16 == 0,
            "model.attention_head_dim",
            self.attention_head_dim,
            "must be a positive multiple of 16 (3D rotary embeddings split it 2:3:3 into even parts)",
        )
        for name in ("num_layers", "num_attention_heads", "max_text_tokens", "time_embed_dim", "patch_size"):
            check(getattr(self, name) >= 1, f"model.{name}", getattr(self, name), "must be >= 1")


@dataclass
class TrainGeneratorConfig:
    """Key-frame generator fine-tuning (section ``train_generator``)."""

    model: GeneratorConfig = field(default_factory=GeneratorConfig)
    # paper: AdamW, lr 2e-5, batch 1 (fine-tuning 5B); from scratch here, so higher
    loop: LoopConfig = field(
        default_factory=lambda: LoopConfig(
            steps=4500, batch_size=8, lr=5e-4, weight_decay=1e-4, betas=[0.9, 0.95], checkpoint_every=250
        )
    )
    # Where the clips' VAE latents are kept while training (kw.latent_cache): memory (small runs) or disk (an
    # HDF5 file beside the checkpoints, read per sample: a full-size training set never sits in memory).
    latent_cache: str = "memory"

    def __post_init__(self) -> None:
        check(self.latent_cache in ("memory", "disk"), "latent_cache", self.latent_cache, "expected memory or disk")
        check(
            not self.model.lora_rank or self.model.lora_base_dtype == "float32" or self.loop.mixed_precision != "no",
            "model.lora_base_dtype",
            self.model.lora_base_dtype,
            "a half-precision frozen base needs loop.mixed_precision bf16 or fp16 (autocast), or float32",
        )
