"""Does the generator read the word that picks the destination? Its response to swapping the plate in the prompt.

On the seen-task suite's "pick up the <cube> and place it on the <plate> plate" episodes (``data/prepared/eval.h5``,
suite ``libero_90_heldin``, their key frames), each generator folder given is called once at t = 999 (pure noise,
the tiny profile's one sampling step) with the episode's prompt and with the other plate's (pink <-> black), and
the change of its x0 estimate of the residual latents is compared with how far the two tasks' training means
(``data/prepared/train.h5``) differ: mean squares per latent number, and the projection of the change onto that
difference (1: the model moves exactly as the task means do; 0: it ignores the word). Run after ``dvc repro``:

    python benchmarks/prompt_sensitivity.py models/generator [/tmp/kw-designs/<design>/model-2000 ...]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from generator_fit import pure_noise_x0, split_latents
from kw.config import load_section
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.text import TextEncoder
from kw.generator.vae import load_vae

SUITE = "libero_90_heldin"


def other_plate(text: str) -> str:
    """The same instruction or task name with the pink and black plates exchanged."""
    return text.replace("pink", "\0").replace("black", "pink").replace("\0", "black")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("generators", nargs="+", help="generator model folders (train_generator's output)")
    args = parser.parse_args()
    cfg = load_section(TrainGeneratorConfig, "train_generator").model
    vae = load_vae("models/vae", load_section(VaeConfig, "train_vae.model"))
    _, train_tasks, _, train = split_latents(vae, cfg, "train")
    clips, tasks, suites, held = split_latents(vae, cfg, "eval")
    rows = [i for i in np.flatnonzero(suites == SUITE) if "pink" in tasks[i] or "black" in tasks[i]]
    residual = (train["latent_mean"] - train["image_latents"]).flatten(1)

    def task_mean(task: str) -> torch.Tensor:
        return residual[torch.from_numpy(train_tasks == task)].mean(0)

    apart = torch.stack([task_mean(tasks[i]) - task_mean(other_plate(tasks[i])) for i in rows])
    encoder = TextEncoder(cfg.text_encoder, cfg.max_text_tokens, cfg.pretrained)
    prompts = encoder.encode([clips.instructions[i] for i in rows])
    swapped = encoder.encode([other_plate(clips.instructions[i]) for i in rows])
    image = held["image_latents"][rows]
    torch.manual_seed(0)
    noise = torch.randn_like(image)
    height, width = clips[0].shape[1:3]
    print(f"{len(rows)} episodes of {SUITE}; the two plates' task means differ by {apart.square().mean():.4f}")
    for folder in args.generators:
        change = (
            pure_noise_x0(folder, vae, cfg, noise, image, prompts, height, width)
            - pure_noise_x0(folder, vae, cfg, noise, image, swapped, height, width)
        ).flatten(1)
        projection = (change * apart).sum() / apart.square().sum()
        print(f"{folder}: output change {change.square().mean():.4f}, projection onto the task means' {projection:.3f}")


if __name__ == "__main__":
    main()
