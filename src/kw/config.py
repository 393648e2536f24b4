"""Typed, validated stage configurations.

Each pipeline stage reads one section of ``params.yaml`` (composed by hydra from ``conf/``) into a dataclass
declared here. Loading is strict: an unknown key, a value of the wrong type or an out-of-range value raises
:class:`ConfigError` naming the file, the dotted key and the offending value. Structure and types are checked
by OmegaConf's structured configs; value ranges by each dataclass's ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, List, Mapping, Type, TypeVar

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from kw.errors import InputError
from kw.weights import check_param_path

T = TypeVar("T")

LIBERO_SUITES = ("libero_90", "libero_10", "libero_goal", "libero_object", "libero_spatial")
FLIP_MODES = ("rot180", "vflip", "none")
BAD_EPISODE_POLICIES = ("raise", "skip")
SELECTIONS = ("rdp", "uniform")
SIM_BACKENDS = ("robosuite", "procedural")
OPTIMIZERS = ("adamw", "adam")
PRECISIONS = ("no", "fp16", "bf16")


class ConfigError(InputError):
    """A parameter is unknown, of the wrong type or out of range."""


def _check(cond: bool, key: str, value: Any, why: str) -> None:
    if not cond:
        raise ConfigError(f"{key}={value!r}: {why}")


@dataclass
class SimulateConfig:
    """Embedded data source written in the LIBERO HDF5 schema (section ``simulate``)."""

    # robosuite: physically simulated Panda demos (the ``sim`` extra), minutes; procedural: numpy/OpenCV
    # drawings, seconds, for tests and smoke runs. Both write the same LIBERO schema.
    backend: str = "robosuite"
    seed: int = 0
    train_tasks: int = 6  # task files in the training suite (libero_90)
    eval_tasks: int = 2  # task files in each of the four held-out suites
    demos_per_task: int = 10  # demos per training task file
    eval_demos_per_task: int = 10  # demos per held-out task file
    image_size: int = 128  # LIBERO stores 128x128 renders
    # Demo length in control steps. procedural: the raw length range; robosuite: attempts shorter than
    # min_steps are rejected (their no-op-free part could be under prepare's 81 frames), max_steps is unused.
    min_steps: int = 110
    max_steps: int = 160
    workers: int = 2  # robosuite: worker processes, one simulator each (results do not depend on it)

    def __post_init__(self) -> None:
        _check(self.backend in SIM_BACKENDS, "simulate.backend", self.backend, f"expected one of {SIM_BACKENDS}")
        for name in ("train_tasks", "eval_tasks", "demos_per_task", "eval_demos_per_task", "workers"):
            _check(getattr(self, name) >= 1, f"simulate.{name}", getattr(self, name), "must be >= 1")
        _check(self.image_size >= 32, "simulate.image_size", self.image_size, "must be >= 32")
        _check(40 <= self.min_steps <= self.max_steps, "simulate.min_steps", self.min_steps,
               f"must satisfy 40 <= min_steps <= max_steps ({self.max_steps})")


@dataclass
class PrepareConfig:
    """LIBERO demos -> fixed-length episodes (section ``prepare``)."""

    frames: int = 81  # frames per prepared episode (paper: 81 at 16 Hz)
    fps: int = 16  # rate recorded for the resampled clip
    height: int = 64
    width: int = 64
    camera: str = "agentview_rgb"
    flip: str = "rot180"  # LIBERO renders are upside down; WorldVLA rotates them by 180 degrees
    noop_threshold: float = 1e-4  # ||action[:6]|| below this, with an unchanged gripper command, is a no-op
    min_steps: int = 81  # episodes with fewer steps after no-op removal are dropped (no frame is repeated)
    train_suites: List[str] = field(default_factory=lambda: ["libero_90"])
    eval_suites: List[str] = field(default_factory=lambda: ["libero_10", "libero_goal", "libero_object",
                                                            "libero_spatial"])
    on_bad_episode: str = "raise"  # raise: stop with the file/demo/key; skip: count it in meta.json
    compression: int = 4  # gzip level of the prepared HDF5 frames

    def __post_init__(self) -> None:
        _check(self.frames >= 2, "prepare.frames", self.frames, "must be >= 2")
        _check(self.fps >= 1, "prepare.fps", self.fps, "must be >= 1")
        for name in ("height", "width"):
            v = getattr(self, name)
            _check(v >= 16 and v % 16 == 0, f"prepare.{name}", v,
                   "must be a positive multiple of 16 (the video VAE downsamples by 8 and patches by 2)")
        _check(self.camera in ("agentview_rgb", "eye_in_hand_rgb"), "prepare.camera", self.camera,
               "expected agentview_rgb or eye_in_hand_rgb")
        _check(self.flip in FLIP_MODES, "prepare.flip", self.flip, f"expected one of {FLIP_MODES}")
        _check(0.0 <= self.noop_threshold < 1.0, "prepare.noop_threshold", self.noop_threshold,
               "must be in [0, 1)")
        _check(self.min_steps >= self.frames, "prepare.min_steps", self.min_steps,
               f"must be >= prepare.frames ({self.frames}) so that no frame is repeated")
        _check(len(self.train_suites) > 0, "prepare.train_suites", self.train_suites, "must not be empty")
        overlap = set(self.train_suites) & set(self.eval_suites)
        _check(not overlap, "prepare.eval_suites", self.eval_suites, f"overlaps train_suites in {sorted(overlap)}")
        _check(self.on_bad_episode in BAD_EPISODE_POLICIES, "prepare.on_bad_episode", self.on_bad_episode,
               f"expected one of {BAD_EPISODE_POLICIES}")
        _check(0 <= self.compression <= 9, "prepare.compression", self.compression, "gzip level must be 0..9")


def structured(cls: Type[T], values: Mapping[str, Any], section: str, source: str = "params") -> T:
    """Build dataclass ``cls`` from ``values`` (section ``section`` of ``source``), strictly."""
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.create(dict(values)))
        return OmegaConf.to_object(merged)  # type: ignore[return-value]
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or getattr(err, "key", None) or "?"
        msg = str(getattr(err, "msg", err)).splitlines()[0]
        raise ConfigError(f"{source}: {section}.{key}: {msg}") from None
    except InputError as err:  # a range check in __post_init__: its key is relative to the section
        text = str(err)
        raise ConfigError(f"{source}: {text if text.startswith(section + '.') else section + '.' + text}") from None


def read_params(path: str | Path = "params.yaml") -> dict:
    """The whole params file as a dict (DVC runs stages from the repository root)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found (run from the repository root, or `make params`)")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not valid YAML ({' '.join(str(err).split())})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


WEIGHT_PATH_FIELDS = ("weights", "pretrained")  # path-valued fields of model configs (see kw.weights)


def check_local_paths(cfg: Any, section: str, source: str = "params") -> None:
    """Every set ``weights``/``pretrained`` field of ``cfg`` (nested too) must exist: a stage about to run checks
    this before touching data, so a missing weights folder in ``full`` fails at once, in one line."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            check_local_paths(value, f"{section}.{f.name}", source)
        elif f.name in WEIGHT_PATH_FIELDS and value and not Path(value).exists():
            raise ConfigError(f"{source}: {section}.{f.name}={value!r}: not found (place the local weights there; "
                              "nothing is downloaded)")


def load_section(cls: Type[T], section: str, path: str | Path = "params.yaml") -> T:
    """Read section ``section`` (dotted for a sub-section, e.g. ``train_vae.model``) of the params file into
    ``cls``, strictly, and check that the weights it names exist."""
    values: Any = read_params(path)
    for depth, name in enumerate(section.split(".")):
        where = ".".join(section.split(".")[: depth + 1])
        if not isinstance(values, Mapping) or name not in values:
            raise ConfigError(f"{path}: section {where!r} is missing")
        values = values[name]
    if not isinstance(values, Mapping):
        raise ConfigError(f"{path}: section {section!r} must be a mapping, got {values!r}")
    cfg = structured(cls, values, section, str(path))
    check_local_paths(cfg, section, str(path))
    return cfg


def as_dict(cfg: Any) -> dict:
    """A config dataclass as plain data (for meta.json)."""
    return dataclasses.asdict(cfg)


@dataclass
class KeyframesConfig:
    """Key-frame selection (section ``keyframes``; the budget is the top-level ``keyframe_ratio``)."""

    selection: str = "rdp"  # rdp: turning points of the state trajectory (the paper); uniform: the ablation
    # State vector for RDP: end-effector position and gripper opening put key frames at reversals of the
    # hand's motion and at grasps/releases (what a person marks); add ee_ori / joint_states to weigh them too.
    state_keys: List[str] = field(default_factory=lambda: ["ee_pos", "gripper_states"])
    normalise_states: bool = True  # z-score each dimension with training-split statistics (units weigh alike)
    frame_multiple: int = 8  # K - 1 must be a multiple of this (CogVideoX1.5's VAE: 8); 1 = any K
    plot_episodes: int = 3  # episodes per split drawn in reports/keyframes

    def __post_init__(self) -> None:
        _check(self.selection in SELECTIONS, "keyframes.selection", self.selection, f"expected one of {SELECTIONS}")
        _check(len(self.state_keys) > 0 and len(set(self.state_keys)) == len(self.state_keys),
               "keyframes.state_keys", self.state_keys, "must be a non-empty list without repeats")
        from kw.data.libero import STATE_KEYS

        unknown = [k for k in self.state_keys if k not in STATE_KEYS]
        _check(not unknown, "keyframes.state_keys", self.state_keys, f"unknown {unknown}; expected names from "
               f"{sorted(STATE_KEYS)}")
        _check(self.frame_multiple >= 1, "keyframes.frame_multiple", self.frame_multiple, "must be >= 1")
        _check(self.plot_episodes >= 0, "keyframes.plot_episodes", self.plot_episodes, "must be >= 0")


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
    log_every: int = 5
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "grad_accum", "log_every"):
            _check(getattr(self, name) >= 1, f"loop.{name}", getattr(self, name), "must be >= 1")
        _check(self.optimizer in OPTIMIZERS, "loop.optimizer", self.optimizer, f"expected one of {OPTIMIZERS}")
        _check(self.lr > 0, "loop.lr", self.lr, "must be > 0")
        _check(len(self.betas) == 2 and all(0 <= b < 1 for b in self.betas), "loop.betas", self.betas,
               "expected two numbers in [0, 1)")
        _check(self.mixed_precision in PRECISIONS, "loop.mixed_precision", self.mixed_precision,
               f"expected one of {PRECISIONS}")
        _check(self.checkpoint_every >= 0 and self.keep_checkpoints >= 1, "loop.checkpoint_every",
               self.checkpoint_every, "must be >= 0 (with keep_checkpoints >= 1)")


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

    def __post_init__(self) -> None:
        check_param_path("model.weights", self.weights)
        _check(self.layer_type in ("basic", "bottleneck"), "model.layer_type", self.layer_type,
               "expected basic or bottleneck")
        _check(len(self.hidden_sizes) == len(self.depths) > 0, "model.hidden_sizes", self.hidden_sizes,
               f"needs one entry per stage of depths {self.depths}")
        _check(self.head_width >= 1, "model.head_width", self.head_width, "must be >= 1")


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

    def __post_init__(self) -> None:
        check_param_path("model.weights", self.weights)
        _check(self.pyramid_levels >= 2, "model.pyramid_levels", self.pyramid_levels, "must be >= 2")
        _check(1 <= self.fusion_pyramid_levels <= self.pyramid_levels, "model.fusion_pyramid_levels",
               self.fusion_pyramid_levels, f"must be in [1, pyramid_levels={self.pyramid_levels}]")
        _check(1 <= self.specialized_levels < self.pyramid_levels, "model.specialized_levels",
               self.specialized_levels, f"must be in [1, pyramid_levels={self.pyramid_levels})")
        _check(1 <= self.sub_levels <= self.pyramid_levels, "model.sub_levels", self.sub_levels,
               f"must be in [1, pyramid_levels={self.pyramid_levels}]")
        _check(len(self.flow_convs) == len(self.flow_filters) == self.specialized_levels + 1, "model.flow_filters",
               self.flow_filters, f"flow_convs and flow_filters need specialized_levels + 1 = "
               f"{self.specialized_levels + 1} entries (the last is shared by coarser levels)")
        _check(self.filters >= 1 and min(self.flow_filters) >= 2, "model.filters", self.filters, "must be >= 1")


@dataclass
class TrainInterpConfig:
    """FILM training (section ``train_interp``)."""

    model: FilmConfig = field(default_factory=FilmConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)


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
        _check((self.clip_frames - 1) % 8 == 0 and self.clip_frames >= 1, "model.clip_frames", self.clip_frames,
               "must be 1 + 8n (what CogVideoX's VAE reconstructs exactly)")
        _check(len(self.block_out_channels) >= 3, "model.block_out_channels", self.block_out_channels,
               "needs at least 3 blocks (two downsamplers compress time by 4, as the pipeline assumes)")
        _check(all(c % self.norm_num_groups == 0 for c in self.block_out_channels), "model.norm_num_groups",
               self.norm_num_groups, f"must divide every block_out_channels {self.block_out_channels}")


@dataclass
class TrainVaeConfig:
    """Tiny VAE training (section ``train_vae``); with ``model.pretrained`` set the stage only records it."""

    model: VaeConfig = field(default_factory=VaeConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)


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
        _check(self.text_encoder in ("minilm", "t5"), "model.text_encoder", self.text_encoder,
               "expected minilm or t5")
        _check(self.patch_size_t in (0, 1, 2), "model.patch_size_t", self.patch_size_t, "expected 0 (none), 1 or 2")
        _check(0 <= self.text_dropout < 1, "model.text_dropout", self.text_dropout, "must be in [0, 1)")
        _check(self.attention_head_dim % 16 == 0, "model.attention_head_dim", self.attention_head_dim,
               "must be a multiple of 16 (3D rotary embeddings split it 2:3:3 into even parts)")


@dataclass
class TrainGeneratorConfig:
    """Key-frame generator fine-tuning (section ``train_generator``)."""

    model: GeneratorConfig = field(default_factory=GeneratorConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    # Where the clips' VAE latents are kept while training (kw.latent_cache): memory (small runs) or disk (an
    # HDF5 file beside the checkpoints, read per sample: a full-size training set never sits in memory).
    latent_cache: str = "memory"

    def __post_init__(self) -> None:
        _check(self.latent_cache in ("memory", "disk"), "latent_cache", self.latent_cache, "expected memory or disk")


@dataclass
class TrainGapConfig:
    """Gap estimator training (section ``train_gap``)."""

    model: GapModelConfig = field(default_factory=GapModelConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)


@dataclass
class RolloutConfig:
    """Rollout of the held-out episodes (section ``rollout``)."""

    max_episodes: int = 0  # 0: every held-out episode
    batch_size: int = 8
    num_inference_steps: int = 20  # diffusion sampling steps (CogVideoX default: 50)
    guidance_scale: float = 2.0  # classifier-free guidance (1 = none)
    warmup_batches: int = 1  # excluded from timing (paper Table 1: warm-up excluded)
    sample_videos: int = 4  # MP4s written for a look
    seed: int = 0

    def __post_init__(self) -> None:
        _check(self.max_episodes >= 0, "rollout.max_episodes", self.max_episodes, "must be >= 0 (0 = all)")
        _check(self.batch_size >= 1, "rollout.batch_size", self.batch_size, "must be >= 1")
        _check(self.num_inference_steps >= 1, "rollout.num_inference_steps", self.num_inference_steps, "must be >= 1")
        _check(self.guidance_scale >= 1, "rollout.guidance_scale", self.guidance_scale, "must be >= 1")
        _check(self.warmup_batches >= 0 and self.sample_videos >= 0, "rollout.warmup_batches", self.warmup_batches,
               "must be >= 0")


def check_keyframe_ratio(ratio: float) -> float:
    """``keyframe_ratio`` is the share of an episode's frames kept as key frames, in (0, 1]."""
    _check(isinstance(ratio, (int, float)) and not isinstance(ratio, bool) and 0.0 < ratio <= 1.0,
           "keyframe_ratio", ratio, "must be a number in (0, 1] (1.0 is the frame-to-frame baseline)")
    return float(ratio)
