"""How close a trained generator comes to a lookup table, in latent space, where one sampling step evaluates it.

On the default run's training clips (``data/prepared/train.h5``, their key frames, the run's VAE), each generator
folder given is called once at t = 999 (pure noise, as the first and only sampling step of the tiny profile) and
its x0 estimate of the residual latents is compared with

- the clips' own residual latents (the training loss at that level, one noise draw), and
- the mean residual of the clip's task (``task mean``: what memorising the tasks, not the episodes, would output).

Printed beside the floor that the task mean itself reaches (in sample and leaving the clip out), all as mean
squared errors per latent number. Run after ``dvc repro``:

    python benchmarks/generator_fit.py models/generator /tmp/kw-designs/<design>/model-2000
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from kw.config import load_section
from kw.data.prepared_split import PreparedDataset
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.lora import load_generator
from kw.generator.model import OFS, GeneratorLoss, build_scheduler, cache_clips, make_pipeline
from kw.generator.text import TextEncoder
from kw.generator.train import load_vae
from kw.training.samples import KeyframeClips


def split_latents(vae, cfg, split: str) -> tuple:
    """A prepared split's key-frame clips, task names ``(N,)``, suites ``(N,)`` and cached latents
    (:func:`kw.generator.model.cache_clips`, the conditioning noise drawn from seed 0)."""
    clips = KeyframeClips(f"data/prepared/{split}.h5", f"data/keyframes/{split}.h5")
    with PreparedDataset(f"data/prepared/{split}.h5") as ds:
        tasks, suites = np.array(ds.column("task")), np.array(ds.column("suite"))
    return clips, tasks, suites, cache_clips(vae, clips, cfg, 0, patch_size_t=cfg.patch_size_t)


def pure_noise_x0(folder, vae, cfg, noise: torch.Tensor, image_latents: torch.Tensor, prompts: torch.Tensor,
                  height: int, width: int, batch: int = 16) -> torch.Tensor:
    """The x0 estimate ``(N, T', C, h, w)`` of the generator in ``folder`` at t = 999 (the tiny profile's one
    sampling step) from ``noise`` and the conditioning ``image_latents`` (both ``(N, T', C, h, w)``), prompt token
    states ``(N, L, D)``; frames of ``height`` x ``width`` pixels."""
    transformer = load_generator(folder).eval()
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg), image_conditioning=cfg.image_conditioning,
                         residual=cfg.residual)
    rotary = GeneratorLoss(pipe, cfg, prompts[0], height, width).rotary(noise.shape[1], "cpu")
    out = []
    with torch.no_grad():
        for s in range(0, len(noise), batch):
            rows = slice(s, s + batch)
            b = len(noise[rows])
            ofs = noise.new_full((b,), OFS) if transformer.config.ofs_embed_dim else None
            out.append(transformer(hidden_states=torch.cat([noise[rows], image_latents[rows]], 2),
                                   encoder_hidden_states=prompts[rows], timestep=torch.full((b,), 999), ofs=ofs,
                                   image_rotary_emb=rotary, return_dict=False)[0])
    return torch.cat(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("generators", nargs="+", help="generator model folders (train_generator's output)")
    args = parser.parse_args()
    cfg = load_section(TrainGeneratorConfig, "train_generator").model
    vae = load_vae("models/vae", load_section(VaeConfig, "train_vae.model"))
    clips, tasks, _, cache = split_latents(vae, cfg, "train")
    residual = cache["latent_mean"] - cache["image_latents"]  # (N, T', C, h, w)
    same = torch.tensor(tasks[:, None] == tasks[None, :], dtype=residual.dtype)  # (N, N)
    flat = residual.flatten(1)
    mean = ((same @ flat) / same.sum(1, keepdim=True)).view_as(residual)
    others = same - torch.eye(len(tasks))
    left_out = ((others @ flat) / others.sum(1, keepdim=True)).view_as(residual)
    print(f"{len(tasks)} training clips: residual energy {residual.square().mean():.4f}; task mean in sample "
          f"{(residual - mean).square().mean():.4f}, leaving the clip out {(residual - left_out).square().mean():.4f}")
    prompts = TextEncoder(cfg.text_encoder, cfg.max_text_tokens, cfg.pretrained).encode(clips.instructions)
    torch.manual_seed(0)
    noise = torch.randn_like(residual)
    height, width = clips[0].shape[1:3]
    for folder in args.generators:
        out = pure_noise_x0(folder, vae, cfg, noise, cache["image_latents"], prompts, height, width)
        print(f"{folder}: to the clips {(residual - out).square().mean():.4f}, to the task mean "
              f"{(mean - out).square().mean():.4f}")


if __name__ == "__main__":
    main()
