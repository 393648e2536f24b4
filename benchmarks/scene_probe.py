"""Can the first frame and the instruction tell where the end effector goes, learned from the training demos?

Before asking the generator to draw the arm reaching the named cube in a new arrangement, ask a small reader to say
where the end effector is at each key frame (``states/ee_pos`` at the key frames of ``data/keyframes``), from the
first frame (64x64) and the instruction (a bag of its words). Each reader trains on the training split
(``data/prepared/train.h5``) and is scored on the validation split (``libero_90_val``: training goals in new
arrangements) and the seen-task suite, as the mean distance in cm over key frames, beside each goal's mean path
(what remembering the instruction gives):

- ``cnn``: three 3x3 convolutions with pixel-coordinate channels, FiLM'd by the prompt, a spatial softmax of 16
  points and an MLP (a visuomotor-policy reader; it can tell a demo by where things stand);
- ``locator``: ``kw.generator.locator.SceneLocator`` as the generator has it (1x1 convolutions FiLM'd by the prompt,
  8 maps, a plan linear in their points and the prompt): it can only read what each pixel shows.

With ``--generator`` (a model folder trained with ``train_generator.model.locator``) it also scores that
generator's own locator, through the run's VAE and text encoder (``params.yaml``), on the same episodes: whether the
maps the generator reads point where the path goes in new arrangements.

A few minutes on 2 cores; reads the workspace's data, so run it after ``dvc repro`` (or ``dvc exp apply NAME``):

    python benchmarks/scene_probe.py [--steps 1500] [--generator models/generator] \
        [--output benchmarks/results/scene_probe.json]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch import nn

from kw.data.prepared_split import PreparedDataset
from kw.generator.locator import SceneLocator
from kw.io import write_json
from kw.keyframes.selection import read_keyframes

SUITES = ("libero_90_val", "libero_90_heldin")


def load(prepared: Path, keyframes: Path, suites=None) -> dict:
    """First frames ``(N, 3, 64, 64)`` in [0, 1], key-frame end-effector positions ``(N, K, 3)`` metres, prompts."""
    with PreparedDataset(prepared) as ds:
        suite = np.array(ds.column("suite"))
        rows = np.arange(len(suite)) if suites is None else np.flatnonzero(np.isin(suite, suites))
        keys = read_keyframes(keyframes).indices[rows]
        first = np.stack([ds.frames_at(int(r), [0])[0] for r in rows])
        ee = np.take_along_axis(ds.states("ee_pos")[rows], keys[..., None], axis=1)
        prompts = [ds.column("instruction")[r] for r in rows]
    return {
        "image": torch.from_numpy(first).permute(0, 3, 1, 2).float() / 255,
        "ee": torch.from_numpy(ee).float(),
        "prompts": prompts,
    }


class CoordinateCNN(nn.Module):
    """3x3 convolutions over ``[rgb, u, v]``, FiLM by the prompt, 16 soft-argmax points, an MLP to the path."""

    def __init__(self, words: int, frames: int, channels: int = 32, points: int = 16):
        super().__init__()
        self.frames = frames
        self.c1, self.c2 = nn.Conv2d(5, channels, 3, padding=1), nn.Conv2d(channels, channels, 3, padding=1)
        self.c3 = nn.Conv2d(channels, points, 3, padding=1)
        self.film = nn.Linear(words, 4 * channels)
        self.mlp = nn.Sequential(nn.Linear(2 * points + words, 256), nn.ReLU(), nn.Linear(256, frames * 3))

    def forward(self, image: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        b, _, h, w = image.shape
        v, u = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        x = torch.cat([image, u.expand(b, 1, h, w), v.expand(b, 1, h, w)], dim=1)
        g1, b1, g2, b2 = self.film(prompt)[:, :, None, None].chunk(4, dim=1)
        x = torch.relu(self.c1(x) * (1 + g1) + b1)
        x = torch.relu(self.c2(x) * (1 + g2) + b2)
        p = torch.softmax(self.c3(x).flatten(2), dim=-1).view(b, -1, h, w)
        return self.mlp(torch.cat([SceneLocator.points(p).flatten(1), prompt], dim=1)).view(b, self.frames, 3)


class LocatorReader(nn.Module):
    """The generator's scene locator on the image's pixels, read out by its own plan."""

    def __init__(self, words: int, frames: int, maps: int = 8):
        super().__init__()
        self.frames, self.locator = frames, SceneLocator(3, maps, words, frames)

    def forward(self, image: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        return self.locator.plan(self.locator.probabilities(image, prompt), prompt, self.frames)


def bag_of_words(prompts: list, vocabulary: list) -> torch.Tensor:
    out = torch.zeros(len(prompts), len(vocabulary))
    for i, text in enumerate(prompts):
        for word in text.replace(",", " ").split():
            if word in vocabulary:
                out[i, vocabulary.index(word)] = 1
    return out


def fit(model: nn.Module, train: dict, prompt: torch.Tensor, steps: int, mean, std) -> nn.Module:
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    target = (train["ee"] - mean) / std
    g = torch.Generator().manual_seed(0)
    for _ in range(steps):
        rows = torch.randint(0, len(target), (32,), generator=g)
        loss = (model(train["image"][rows], prompt[rows]) - target[rows]).square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return model


def error_cm(path: torch.Tensor, truth: torch.Tensor) -> float:
    """Mean distance over episodes and key frames, ``(N, K, 3)`` metres -> cm."""
    return round(float((path - truth).norm(dim=-1).mean()) * 100, 2)


class GeneratorLocator:
    """A trained generator's own locator, read as the generator reads it: the VAE's conditioning latent of the first
    frame and the standardised prompt (the run's VAE and text encoder, ``params.yaml``), each loaded once."""

    def __init__(self, generator_dir: Path):
        import yaml

        from kw.config import load_section
        from kw.generator.config import VaeConfig
        from kw.generator.lora import load_generator
        from kw.generator.text import TextEncoder
        from kw.generator.vae import load_vae

        self.generator = load_generator(generator_dir)
        if not self.generator.config.get("locator"):
            raise SystemExit(f"{generator_dir}: trained without train_generator.model.locator")
        self.vae = load_vae("models/vae", load_section(VaeConfig, "train_vae.model"))
        model = yaml.safe_load(Path("params.yaml").read_text())["train_generator"]["model"]
        self.text = TextEncoder(model["text_encoder"], model["max_text_tokens"], model["pretrained"])

    @torch.no_grad()
    def plan(self, data: dict) -> torch.Tensor:
        """``(N, K, 3)``: the plan for ``data``'s first frames and prompts, in the standardised units of
        ``kw.generator.train.plan_targets`` (the front padding frame of ``patch_size_t`` dropped)."""
        from kw.generator.vae import encode_video
        from kw.visual.tensors import to_model

        frames = torch.stack(
            [to_model((f.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)[None]) for f in data["image"]]
        )
        first = encode_video(self.vae, frames.permute(0, 2, 1, 3, 4))[:, 0]  # (N, C, h, w), the posterior mode
        g = self.generator
        prompt = ((self.text.encode(data["prompts"]) - g.text_mean) / g.text_scale).mean(dim=1)
        locator = g.scene_locator
        plan = locator.plan(locator.probabilities(first, prompt), prompt, locator.frames)
        return plan[:, -data["ee"].shape[1] :]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--generator", type=Path, default=None, help="a model folder trained with a locator")
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results/scene_probe.json"))
    args = parser.parse_args()
    train = load(Path("data/prepared/train.h5"), Path("data/keyframes/train.h5"))
    suites = {s: load(Path("data/prepared/eval.h5"), Path("data/keyframes/eval.h5"), [s]) for s in SUITES}
    vocabulary = sorted({w for t in train["prompts"] for w in t.replace(",", " ").split()})
    mean, std = train["ee"].mean(dim=(0, 1)), train["ee"].std(dim=(0, 1))
    goal_mean = {
        t: train["ee"][[i for i, p in enumerate(train["prompts"]) if p == t]].mean(0) for t in train["prompts"]
    }
    result = {"steps": args.steps, "train_demos": len(train["prompts"]), "error_cm": {}}
    readers = {"cnn": CoordinateCNN, "locator": LocatorReader}
    for name, build in readers.items():
        torch.manual_seed(0)
        model = fit(
            build(len(vocabulary), train["ee"].shape[1]),
            train,
            bag_of_words(train["prompts"], vocabulary),
            args.steps,
            mean,
            std,
        )
        model.eval()
        with torch.no_grad():
            for split, data in {"train": train, **suites}.items():
                path = model(data["image"], bag_of_words(data["prompts"], vocabulary)) * std + mean
                result["error_cm"].setdefault(split, {})[name] = error_cm(path, data["ee"])
        print(name, {s: e[name] for s, e in result["error_cm"].items()}, flush=True)
    if args.generator:
        result["generator"] = str(args.generator)
        locator = GeneratorLocator(args.generator)
        # plan_targets' statistics: numpy's std over the training key frames (no Bessel correction)
        plan_std = train["ee"].std(dim=(0, 1), correction=0)
        for split, data in {"train": train, **suites}.items():
            path = locator.plan(data) * plan_std + mean
            result["error_cm"][split]["generator_locator"] = error_cm(path, data["ee"])
    for split, data in {"train": train, **suites}.items():
        path = torch.stack([goal_mean[p] for p in data["prompts"]])
        result["error_cm"][split]["goal_mean"] = error_cm(path, data["ee"])
    write_json(args.output, result)
    print(result)


if __name__ == "__main__":
    main()
