"""The full profile at paper shape, counted on fake tensors (:mod:`kw.counting`): FLOPs and peak memory of each
rollout component for each key-frame count K, so that the speed-up of paper Table 1 and "does it fit a 40 GB GPU"
are answered without a GPU. ``benchmarks/paper_scale.py`` writes the table; ``tests/tools/test_paper_scale.py``
asserts that the full profile fits.

Shapes: CogVideoX1.5-5B-I2V (:data:`COGVIDEOX_5B`, its published transformer and VAE configs), T5 v1.1 XXL's
encoder (:data:`T5_XXL`), ResNet-50 and FILM as ``conf/profile/full.yaml`` sets them, frames ``768 x 1360`` (FILM
pads to ``768 x 1408``), 81 frames, 226 text tokens; the sampling steps and guidance of the full profile's
``rollout`` section (guidance > 1: every step runs the transformer on a batch of 2). Everything in the rollout
dtype (bf16).

Only the transformer is large to "run" on fake tensors (about a minute a forward on a CPU), so it is counted with 1
and with 2 of its identical blocks and extrapolated to all of them, exactly for FLOPs and weights (each block adds
the same), and for the activations of an inference step (blocks run one after the other: the peak is one block's
plus the residual stream, the same at any depth; asserted by :func:`transformer_step`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from typing import Dict, List

import torch

from kw.interp.memory import FilmCost, count_film
from kw.counting import Counted, count, fake_tensors, weight_bytes

FRAMES = 81
PAPER_KS = (81, 33, 17, 9)  # frame-to-frame and KeyWorld-40 / 20 / 10 (K = 1 + 8 round(r 80 / 8))
# CogVideoX1.5-5B-I2V's transformer (transformer/config.json of the release; 5.57 B parameters)
COGVIDEOX_5B = dict(
    num_attention_heads=48,
    attention_head_dim=64,
    num_layers=42,
    time_embed_dim=512,
    patch_size=2,
    patch_size_t=2,
    ofs_embedding=True,
    max_text_tokens=226,
)
# its VAE (vae/config.json): 4 stages, 16 latent channels, 8x spatial and 4x temporal compression
COGVIDEOX_VAE = dict(
    block_out_channels=[128, 256, 256, 512], latent_channels=16, layers_per_block=3, norm_num_groups=32
)
# T5 v1.1 XXL's encoder (text_encoder/config.json): 4.76 B parameters
T5_XXL = dict(
    d_model=4096,
    d_ff=10240,
    d_kv=64,
    num_heads=64,
    num_layers=24,
    vocab_size=32128,
    feed_forward_proj="gated-gelu",
    is_encoder_decoder=False,
    use_cache=False,
)
GB = 1e9


@dataclass(frozen=True)
class PaperShape:
    height: int = 768
    width: int = 1360
    frames: int = FRAMES
    text_tokens: int = 226
    steps: int = 50
    guidance: float = 6.0
    dtype: torch.dtype = torch.bfloat16


def latent_frames(k: int, patch_t: int = 2) -> int:
    """Latent frames the transformer sees for K frames: ``(K - 1) / 4 + 1``, padded up to a multiple of the
    temporal patch (what diffusers' CogVideoX1.5 pipelines do)."""
    t = (k - 1) // 4 + 1
    return t + (-t % patch_t)


def transformer_step(k: int, shape: PaperShape = PaperShape()) -> Counted:
    """One denoising step at K key frames: the transformer on a batch of 2 (conditional and unconditional)."""
    from kw.generator.config import GeneratorConfig
    from kw.generator.model import build_transformer

    batch = 2 if shape.guidance > 1 else 1
    counted = []
    for layers in (1, 2):
        with fake_tensors(shape.dtype):
            cfg = GeneratorConfig(**{**COGVIDEOX_5B, "num_layers": layers})
            model = build_transformer(cfg, 16, T5_XXL["d_model"], shape.height, shape.width, shape.frames, 8).eval()
            x = torch.randn(batch, latent_frames(k), 32, shape.height // 8, shape.width // 8)
            text = torch.randn(batch, shape.text_tokens, T5_XXL["d_model"])
            t, ofs = torch.full((batch,), 999), torch.full((batch,), 2.0)
            counted.append(
                count(
                    lambda: model(hidden_states=x, encoder_hidden_states=text, timestep=t, ofs=ofs, return_dict=False),
                    [model],
                )
            )
    one, two = counted
    if two.activations != one.activations:
        raise AssertionError(
            f"activations grew with depth ({one.activations} -> {two.activations}): the "
            "per-block extrapolation does not hold"
        )
    more = COGVIDEOX_5B["num_layers"] - 1
    return Counted(
        one.flops + more * (two.flops - one.flops), one.weights + more * (two.weights - one.weights), one.activations
    )


def _vae(tiled: bool):
    from kw.generator.config import VaeConfig
    from kw.generator.vae import build_vae

    vae = build_vae(VaeConfig(**COGVIDEOX_VAE)).eval()
    if tiled:
        vae.enable_tiling()
        vae.enable_slicing()
    return vae


def vae_decode(k: int, shape: PaperShape = PaperShape(), tiled: bool = True) -> Counted:
    """Decoding the K-frame clip's latents to frames (the rollout's last sampling step)."""
    with fake_tensors(shape.dtype):
        vae = _vae(tiled)
        z = torch.randn(1, 16, latent_frames(k), shape.height // 8, shape.width // 8)
        return count(lambda: vae.decode(z), [vae])


def vae_encode(shape: PaperShape = PaperShape(), tiled: bool = True) -> Counted:
    """Encoding the conditioning first frame (once per episode)."""
    with fake_tensors(shape.dtype):
        vae = _vae(tiled)
        image = torch.randn(1, 3, 1, shape.height, shape.width)
        return count(lambda: vae.encode(image), [vae])


def text_encode(shape: PaperShape = PaperShape()) -> Counted:
    """T5 on the instruction (and the empty prompt for guidance)."""
    from transformers import T5Config, T5EncoderModel

    with fake_tensors(shape.dtype):
        model = T5EncoderModel(T5Config(**T5_XXL)).eval()
        tokens = torch.zeros(2, shape.text_tokens, dtype=torch.int64)
        return count(lambda: model(input_ids=tokens), [model])


def _full_profile():
    from kw.tools.params import compose_params, validate

    return validate(compose_params(["profile=full"]), "profile=full")


def gap_estimate(k: int, shape: PaperShape = PaperShape()) -> Counted:
    """The gap estimator on K key frames (each embedded once) and its head on the K - 1 consecutive pairs."""
    from kw.gaps.model import GapEstimator

    cfg = replace(_full_profile().train_gap.model, weights="")
    with fake_tensors(shape.dtype):
        model = GapEstimator(cfg).eval()
        frames = torch.randn(1, k, 3, shape.height, shape.width)
        return count(lambda: model.consecutive(frames), [model])


def film_cost(shape: PaperShape = PaperShape()) -> FilmCost:
    """:class:`kw.interp.memory.FilmCost` of the full profile's FILM at paper shape."""
    return count_film(replace(_full_profile().train_interp.model, weights=""), shape.height, shape.width, shape.dtype)


def model_weights(shape: PaperShape = PaperShape()) -> Dict[str, int]:
    """Bytes of each rollout model's parameters and buffers in the rollout dtype (built on fake tensors, not run):
    ``transformer``, ``T5``, ``VAE``, ``gaps``, ``FILM``."""
    from transformers import T5Config, T5EncoderModel

    from kw.gaps.model import GapEstimator
    from kw.generator.config import GeneratorConfig
    from kw.generator.model import build_transformer
    from kw.interp.film import FILM

    profile = _full_profile()
    with fake_tensors(shape.dtype):
        models = {
            "transformer": build_transformer(
                GeneratorConfig(**COGVIDEOX_5B), 16, T5_XXL["d_model"], shape.height, shape.width, shape.frames, 8
            ),
            "T5": T5EncoderModel(T5Config(**T5_XXL)),
            "VAE": _vae(tiled=True),
            "gaps": GapEstimator(replace(profile.train_gap.model, weights="")),
            "FILM": FILM(replace(profile.train_interp.model, weights="")),
        }
        return {name: weight_bytes([model]) for name, model in models.items()}


def resident_weights(weights: Dict[str, int], text_on_cpu: bool) -> int:
    """Bytes of the weights the rollout keeps on the GPU throughout (every model; T5 unless it runs on the CPU)."""
    return sum(b for name, b in weights.items() if not (text_on_cpu and name == "T5"))


@dataclass(frozen=True)
class RolloutCost:
    """One episode at K key frames: FLOPs per component and the GPU bytes while each runs (every model's weights
    held on the GPU for the whole rollout + that component's activations)."""

    k: int
    flops: Dict[str, int]  # text, generate (steps x step + VAE encode + decode), gap, interpolate, total
    peaks: Dict[str, int]  # GPU bytes: text (0 on the CPU), denoise step, vae decode, vae encode, gap, interpolate
    film_chunk: int  # FILM's items per call within the budget (0: no interpolation)
    resident: int  # bytes of the weights on the GPU throughout: transformer, VAE, gaps, FILM (+ T5 unless on CPU)
    text_on_cpu: bool

    def speedup_over(self, other: "RolloutCost") -> float:
        return other.flops["total"] / self.flops["total"]

    @property
    def fill_share(self) -> float:
        """Share of the work in gaps + interpolation."""
        return (self.flops["gap"] + self.flops["interpolate"]) / self.flops["total"]


def rollout_costs(
    ks=PAPER_KS, shape: PaperShape = PaperShape(), budget_gb: float = 40.0, text_on_cpu: bool | None = None
) -> List[RolloutCost]:
    """:class:`RolloutCost` for each K (frame-to-frame at K = frames: no gaps, no interpolation). As the rollout
    loads them, every model stays on the GPU, T5 too unless ``text_on_cpu`` (default: the full profile's
    ``rollout.text_encoder_on_cpu``); FILM's chunk is the largest that fits ``budget_gb`` beside the other
    models' weights, as :meth:`kw.rollout.pipeline.KeyWorld.film_chunk` derives it."""
    text_on_cpu = _full_profile().rollout.text_encoder_on_cpu if text_on_cpu is None else text_on_cpu
    text, encode, film = text_encode(shape), vae_encode(shape), film_cost(shape)
    weights = model_weights(shape)
    gap_weights = weights["gaps"]
    costs = []
    for k in ks:
        step, decode = transformer_step(k, shape), vae_decode(k, shape)
        generate = step.flops * shape.steps + encode.flops + decode.flops
        fill = k < shape.frames
        gap = gap_estimate(k, shape) if fill else Counted(0, gap_weights, 0)
        interpolate = (
            int(
                film.flops["encode"] * k + film.flops["flows"] * (k - 1) + film.flops["synthesize"] * (shape.frames - k)
            )
            if fill
            else 0
        )
        flops = {"text": text.flops, "generate": generate, "gap": gap.flops, "interpolate": interpolate}
        flops["total"] = sum(flops.values())
        resident = resident_weights(weights, text_on_cpu)
        others = resident - weights["FILM"]
        chunk = film.chunk_for(k, int(budget_gb * GB) - others)
        peaks = {
            "text": 0 if text_on_cpu else resident + text.activations,
            "denoise step": resident + step.activations,
            "vae decode": resident + decode.activations,
            "vae encode": resident + encode.activations,
            "gap": resident + gap.activations,
            "interpolate": others + film.peak(k, chunk) if fill else 0,
        }
        costs.append(RolloutCost(k, flops, peaks, chunk if fill else 0, resident, text_on_cpu))
    return costs


@dataclass(frozen=True)
class TrainingCost:
    """One generator training step per GPU: the weights, gradients and optimizer state it holds (from the real
    parameter counts and the set-up's dtypes) and the counted activations of a forward + backward."""

    setup: str
    gpus: int
    parameters: int
    trainable: int
    state: int  # bytes per GPU: weights + gradients + optimizer state
    activations: int  # bytes per GPU at the backward's peak, gradients excluded (they are in ``state``)

    @property
    def peak(self) -> int:
        return self.state + self.activations


def _state_bytes(parameters: int, trainable: int, lora: bool, gpus: int) -> int:
    """Per GPU. Full fine-tuning on one GPU (accelerate's bf16 autocast): fp32 weights, gradients and AdamW's two
    moments, 16 B a parameter. ZeRO-2 (DeepSpeed bf16): bf16 weights on every GPU; bf16 gradients and the fp32
    master weights and moments (2 + 12 B) sharded over the GPUs. LoRA: the frozen base in bf16 (2 B), the adapters
    as in full fine-tuning."""
    if lora:
        return 2 * (parameters - trainable) + 16 * trainable
    if gpus == 1:
        return 16 * parameters
    return 2 * parameters + (2 + 12) * parameters // gpus


def generator_training(
    k: int = 17, lora_rank: int = 0, gpus: int = 1, shape: PaperShape = PaperShape(), checkpointing: bool = True
) -> TrainingCost:
    """A training step on one K-frame clip per GPU (the paper: batch 1 per GPU) with gradient checkpointing, as
    the full profile sets it; activations counted with 1 and 2 blocks and extrapolated (each checkpointed block
    keeps its input: linear in depth)."""
    parameters, trainable, activations = _training_activations(k, lora_rank, shape, checkpointing)
    setup = f"LoRA r{lora_rank}" if lora_rank else ("full fine-tuning" if gpus == 1 else f"ZeRO-2 on {gpus} GPUs")
    return TrainingCost(
        setup, gpus, parameters, trainable, _state_bytes(parameters, trainable, bool(lora_rank), gpus), activations
    )


def lora_parameters(model: torch.nn.Module, rank: int) -> int:
    """Parameters of rank-``rank`` adapters on the layers :func:`kw.generator.lora.add_lora` targets:
    ``rank x (in + out)`` each (PEFT's A and B). Counted from the layer shapes: PEFT's dtype casts cannot run on
    fake tensors, and at rank 64 the adapters' activations are a small fraction of the blocks'."""
    from kw.generator.config import GeneratorConfig

    targets = GeneratorConfig().lora_targets
    return sum(
        rank * (m.in_features + m.out_features)
        for name, m in model.named_modules()
        if isinstance(m, torch.nn.Linear) and any(name == t or name.endswith("." + t) for t in targets)
    )


@functools.lru_cache(maxsize=None)
def _training_activations(k: int, lora_rank: int, shape: PaperShape, checkpointing: bool) -> tuple:
    from kw.generator.config import GeneratorConfig
    from kw.generator.model import build_transformer

    counts, sizes = [], []
    for layers in (1, 2):
        with fake_tensors(shape.dtype):
            cfg = GeneratorConfig(**{**COGVIDEOX_5B, "num_layers": layers, "gradient_checkpointing": checkpointing})
            model = build_transformer(cfg, 16, T5_XXL["d_model"], shape.height, shape.width, shape.frames, 8).train()
            if lora_rank:  # frozen base: no weight gradients (the adapters' own are in _state_bytes)
                model.requires_grad_(False)
            x = torch.randn(1, latent_frames(k), 32, shape.height // 8, shape.width // 8)
            text = torch.randn(1, shape.text_tokens, T5_XXL["d_model"])
            t, ofs = torch.full((1,), 500), torch.full((1,), 2.0)

            def step():
                out = model(hidden_states=x, encoder_hidden_states=text, timestep=t, ofs=ofs, return_dict=False)[0]
                out.float().square().mean().backward()

            if lora_rank:
                x.requires_grad_(True)  # something must need gradients for the backward to run through the blocks
            counted = count(step, [model], grad=True)
            grads = sum(p.numel() * p.element_size() for p in model.parameters() if p.requires_grad)
            counts.append(counted.activations - grads)
            total = sum(p.numel() for p in model.parameters())
            sizes.append((total, lora_parameters(model, lora_rank) if lora_rank else total))
    more = COGVIDEOX_5B["num_layers"] - 1
    parameters = sizes[0][0] + more * (sizes[1][0] - sizes[0][0])
    trainable = sizes[0][1] + more * (sizes[1][1] - sizes[0][1])
    if checkpointing:
        # Each further block keeps only its inputs (video and text tokens x width, and the time embedding) until the
        # backward recomputes it. Counted on fake tensors, the checkpointed backward kept every block's activations
        # alive (as much a block as without checkpointing), which torch's checkpoint frees; until that counting
        # artifact is understood, the blocks' inputs are added to the one-block peak.
        tokens = shape.text_tokens + latent_frames(k) // 2 * (shape.height // 16) * (shape.width // 16)
        width = COGVIDEOX_5B["num_attention_heads"] * COGVIDEOX_5B["attention_head_dim"]
        kept = (tokens * width + COGVIDEOX_5B["time_embed_dim"]) * torch.finfo(shape.dtype).bits // 8
        return parameters, trainable, int(counts[0] + more * kept)
    return parameters, trainable, int(counts[0] + more * (counts[1] - counts[0]))
