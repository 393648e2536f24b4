"""Where the default run's quality goes, measured on its trained models.

For a few clips of each split (train and eval), it prints:
- static: the first frame repeated, scored against the true key frames;
- vae: the true key frames through the VAE and back, for the whole 17-frame clip and for the first frame alone;
- the generated key frames at several guidance scales, scored against the truth and against the VAE's own
  reconstruction. The latter is the best any generator can do through this decoder: high on train but low on
  eval means the generator memorises instead of generalising.

PSNR in dB over the key frames (``kw.evaluation.quality.psnr``). Run after ``dvc repro``, from the repo root:

    python benchmarks/bench_quality_ceilings.py [--clips 8] [--guidance 1 2 4] [--steps 20]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from kw.evaluation.quality import psnr
from kw.rollout.config import RolloutConfig
from kw.rollout.pipeline import KeyWorld
from kw.training.samples import KeyframeClips
from kw.visual.tensors import to_model, to_uint8


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=8, help="clips per split, spread evenly over it")
    parser.add_argument("--guidance", type=float, nargs="+", default=[1.0, 2.0, 4.0])
    parser.add_argument("--steps", type=int, default=20, help="sampler steps")
    args = parser.parse_args()
    models = KeyWorld.load("models/vae", "models/generator", "models/gap", "models/interp", torch.device("cpu"))
    for split in ("train", "eval"):
        clips = KeyframeClips(f"data/prepared/{split}.h5", f"data/keyframes/{split}.h5")
        idx = list(range(0, len(clips), max(1, len(clips) // args.clips)))[: args.clips]
        true = [clips[i] for i in idx]
        x = torch.stack([to_model(c) for c in true])  # (B, K, 3, H, W)
        recon = to_uint8(models.reconstruct(x))
        first = to_uint8(models.reconstruct(x[:, :1]))
        static = np.mean([psnr(np.repeat(t[:1], len(t), 0), t) for t in true])
        print(
            f"{split}: static {static:.2f}  vae clip {np.mean([psnr(r, t) for r, t in zip(recon, true)]):.2f}"
            f"  vae first frame {np.mean([psnr(f, t[:1]) for f, t in zip(first, true)]):.2f}"
        )
        prompts = [clips.instructions[i] for i in idx]
        for g in args.guidance:
            cfg = RolloutConfig(num_inference_steps=args.steps, guidance_scale=g)
            out = to_uint8(models.generate_keyframes(x[:, 0], prompts, x.shape[1], cfg, list(range(len(idx)))))
            print(
                f"  generated, guidance {g:g}: vs truth {np.mean([psnr(o, t) for o, t in zip(out, true)]):.2f}"
                f"  vs vae recon {np.mean([psnr(o, r) for o, r in zip(out, recon)]):.2f}"
                f"  first frame {np.mean([psnr(o[:1], t[:1]) for o, t in zip(out, true)]):.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
