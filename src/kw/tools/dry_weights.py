"""Random weights in the real checkpoints' layouts, for the full-shape dry run (``make full-dry-run``).

The ``full_dry`` profile is ``full`` with every width cut down: it names weights under ``weights/dry/`` exactly as
``full`` names the real ones. :func:`write_dry_weights` reads the params file and writes, with seeded random
weights, each path it names, in the layout the real file has, so that every ``full`` loader (from_pretrained of a
CogVideoX folder with ``transformer/`` (``patch_size_t`` 2, ``ofs`` embedding), ``vae/``, ``text_encoder/`` (T5),
``tokenizer/``, ``scheduler/``; a transformers ResNet folder (bottleneck blocks); FILM's converted safetensors at
the full pyramid depth) runs on it. Shapes follow the params, so they always match what the stages build.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import torch

from kw.config import load_section, read_params
from kw.data.config import PrepareConfig
from kw.errors import InputError
from kw.gaps.config import TrainGapConfig
from kw.generator.config import TrainGeneratorConfig, TrainVaeConfig
from kw.interp.config import TrainInterpConfig
from kw.keyframes.rdp import keyframe_count

log = logging.getLogger(__name__)
T5_WIDTH = 32  # d_model of the toy T5 encoder (= the transformer's text_embed_dim)


def _cogvideox_folder(root: Path, params: str, gen, vae_cfg) -> None:
    """A CogVideoX1.5-I2V checkpoint folder for the ``gen`` / ``vae_cfg`` model configs at ``params``' frame size."""
    from transformers import AutoTokenizer, T5Config, T5EncoderModel

    from kw.generator.model import build_scheduler, build_transformer, latent_geometry
    from kw.generator.text import minilm_folder
    from kw.generator.vae import build_vae

    prep = load_section(PrepareConfig, "prepare", params)
    frames = keyframe_count(float(read_params(params)["keyframe_ratio"]), prep.frames)
    vae = build_vae(dataclasses.replace(vae_cfg, pretrained="", kind="cogvideox"))
    vae.save_pretrained(root / "vae")
    spatial, _, _ = latent_geometry(vae, prep.height, prep.width, gen.patch_size)
    scratch = dataclasses.replace(gen, pretrained="", lora_rank=0)
    transformer = build_transformer(
        scratch, vae.config.latent_channels, T5_WIDTH, prep.height, prep.width, frames, spatial
    )
    transformer.save_pretrained(root / "transformer")
    build_scheduler(scratch).save_pretrained(root / "scheduler")
    T5EncoderModel(
        T5Config(vocab_size=30522, d_model=T5_WIDTH, d_kv=8, d_ff=64, num_layers=1, num_heads=4)
    ).save_pretrained(root / "text_encoder")
    AutoTokenizer.from_pretrained(minilm_folder(), local_files_only=True).save_pretrained(root / "tokenizer")


def write_dry_weights(params: str | Path = "params.yaml") -> list:
    """Write every weights path ``params`` names (all under ``weights/dry/``); returns the paths written."""
    from safetensors.torch import save_file
    from transformers import ResNetConfig, ResNetModel

    from kw.interp.film import FILM

    gap = load_section(TrainGapConfig, "train_gap", params, check_paths=False).model
    film = load_section(TrainInterpConfig, "train_interp", params, check_paths=False).model
    gen = load_section(TrainGeneratorConfig, "train_generator", params, check_paths=False).model
    vae = load_section(TrainVaeConfig, "train_vae", params, check_paths=False).model
    paths = [p for p in (gap.weights, film.weights, vae.pretrained, gen.pretrained) if p]
    outside = [p for p in paths if not Path(p).as_posix().startswith("weights/dry/")]
    if outside or not paths:
        raise InputError(
            f"{params}: the dry run writes only under weights/dry/, but the params name "
            f"{outside or 'no weights'} (compose with profile=full_dry)"
        )
    torch.manual_seed(0)
    written = []
    if gap.weights:
        ResNetModel(
            ResNetConfig(
                num_channels=3,
                embedding_size=gap.embedding_size,
                hidden_sizes=gap.hidden_sizes,
                depths=gap.depths,
                layer_type=gap.layer_type,
            )
        ).save_pretrained(gap.weights)
        written.append(gap.weights)
    if film.weights:
        model = FILM(dataclasses.replace(film, weights=""))
        Path(film.weights).parent.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, film.weights)
        written.append(film.weights)
    for folder in sorted({p for p in (vae.pretrained, gen.pretrained) if p}):
        _cogvideox_folder(Path(folder), str(params), gen, vae)
        written.append(folder)
    for path in written:
        log.info("dry weights: %s", path)
    return written
