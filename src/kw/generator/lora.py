"""LoRA fine-tuning of the key-frame generator, through diffusers' PEFT integration (``peft``).

With ``train_generator.model.lora_rank`` > 0 the pretrained transformer (``model.pretrained``) is frozen and
low-rank adapters are added to the attention projections (``model.lora_targets``, CogVideoX's fine-tuning default
``to_q``, ``to_k``, ``to_v``, ``to_out.0``): only they are optimised, so one GPU can fine-tune CogVideoX1.5-5B
(README, "Memory"). The model folder then holds the adapter alone (``transformer_lora/``, PEFT's safetensors with
its config in the metadata), a few MB instead of the 11 GB transformer; :func:`load_generator` rebuilds the
generator as the base transformer from ``model.pretrained`` with the adapter loaded on top and merged into its
weights (inference then costs what the base does).

The frozen base may be held in ``lora_base_dtype`` (bfloat16 in ``full``: half the memory of fp32); the adapter's
own weights are cast to fp32 after PEFT adds them in the base's dtype (diffusers' LoRA scripts do the same), and
PEFT casts activations between the two.

Conventions: adapter scale ``lora_alpha / lora_rank`` (``lora_alpha`` 0 means equal to the rank: scale 1); the
adapter's B matrices start at zero (PEFT's default), so step 0 is the base model exactly.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from kw.errors import InputError
from kw.generator.config import GeneratorConfig
from kw.weights import load_pretrained

TRANSFORMER = "transformer"  # the fully trained transformer, diffusers' layout
ADAPTER = "transformer_lora"  # the LoRA adapter, PEFT's layout
ADAPTER_WEIGHTS = "pytorch_lora_weights.safetensors"  # diffusers' file name for it


def add_lora(transformer: torch.nn.Module, cfg: GeneratorConfig) -> torch.nn.Module:
    """Freeze ``transformer`` and add the trainable adapter ``cfg`` describes (in place; returned)."""
    from peft import LoraConfig

    transformer.requires_grad_(False).to(getattr(torch, cfg.lora_base_dtype))  # frozen: needs no fp32 master copy
    transformer.add_adapter(
        LoraConfig(
            r=cfg.lora_rank,
            lora_alpha=cfg.lora_alpha or cfg.lora_rank,
            init_lora_weights=True,
            target_modules=list(cfg.lora_targets),
        )
    )
    # PEFT gives the adapter its base layer's dtype: in bf16, AdamW's small updates would round away
    from diffusers.training_utils import cast_training_params

    cast_training_params(transformer, torch.float32)
    return transformer


def trainable_parameters(model: torch.nn.Module) -> int:
    """How many parameters the optimizer updates."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def save_generator(folder: Path, transformer: torch.nn.Module, cfg: GeneratorConfig) -> None:
    """The trained generator into model folder ``folder``: the adapter alone with LoRA, else the transformer."""
    if cfg.lora_rank:
        transformer.save_lora_adapter(str(folder / ADAPTER), weight_name=ADAPTER_WEIGHTS)
    else:
        transformer.save_pretrained(folder / TRANSFORMER)


def saved_class(folder: Path):
    """The model class a saved transformer folder names (``config.json``'s ``_class_name``): diffusers'
    ``CogVideoXTransformer3DModel``, or ``kw.generator.latent_head.KeyframeTransformer``."""
    from kw.generator.latent_head import transformer_class

    try:
        config = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        config = {}  # load_pretrained names what is missing or broken
    return transformer_class(config if isinstance(config, dict) else {})


def load_generator(generator_dir: str | Path) -> torch.nn.Module:
    """The trained generator of a model folder (frozen, eval mode): its transformer, or its base transformer
    (``config.json``'s ``pretrained``) with its LoRA adapter merged in."""
    from diffusers import CogVideoXTransformer3DModel

    folder = Path(generator_dir)
    what = "generator model folder (train_generator's output)"
    if not (folder / ADAPTER).is_dir():
        return (
            load_pretrained(saved_class(folder / TRANSFORMER), what, folder, TRANSFORMER).requires_grad_(False).eval()
        )
    config_file = folder / "config.json"
    if not config_file.is_file():
        raise InputError(f"{folder}: {ADAPTER}/ without config.json (which names the base transformer)")
    base = json.loads(config_file.read_text()).get("pretrained", "")
    if not base:
        raise InputError(f"{config_file}: a LoRA adapter needs the base transformer's folder as 'pretrained'")
    transformer = load_pretrained(CogVideoXTransformer3DModel, f"{config_file}: pretrained", base, TRANSFORMER)
    transformer.load_lora_adapter(
        str(folder / ADAPTER), prefix=None, local_files_only=True, use_safetensors=True, weight_name=ADAPTER_WEIGHTS
    )
    transformer.fuse_lora()
    return transformer.requires_grad_(False).eval()
