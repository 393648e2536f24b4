"""Rollout cost of KeyWorld-10/20/40 against frame-to-frame with the same generator shape (paper Table 1).

Cost does not depend on training, so every model has random weights. For each key-frame count K (9, 17, 33) the
generator samples a K-frame clip, the gap estimator predicts K-1 gaps and FILM fills the rest up to 81 frames;
frame-to-frame samples all 81 frames. Everything runs in one process, one after the other, after one warm-up
rollout per configuration; the ratios of the mean times are printed (the paper: 5.68x at 20%, interpolation
under 7% of the total).

    python benchmarks/bench_rollout.py                      # tiny shape, 64x64, CPU
    python benchmarks/bench_rollout.py --size 128 --layers 8 --heads 8
    python benchmarks/bench_rollout.py --shape cogvideox-5b --steps 4 --device cuda --dtype bf16   # GPU
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from kw.gaps.config import GapModelConfig
from kw.gaps.model import GapEstimator
from kw.generator.config import GeneratorConfig, VaeConfig
from kw.generator.model import build_scheduler, build_transformer, make_pipeline
from kw.generator.vae import build_vae
from kw.interp.config import FilmConfig
from kw.interp.film import FILM
from kw.rollout.config import RolloutConfig
from kw.rollout.rollout import Models, fill, generate_keyframes, predict_gaps

COGVIDEOX_5B = dict(num_attention_heads=48, attention_head_dim=64, num_layers=42, time_embed_dim=512,
                    patch_size=2, patch_size_t=2, ofs_embedding=True, max_text_tokens=226)
COGVIDEOX_VAE = VaeConfig(block_out_channels=[128, 256, 256, 512], latent_channels=16, layers_per_block=3,
                          norm_num_groups=32)
FILM_FULL = FilmConfig(pyramid_levels=7, fusion_pyramid_levels=5, specialized_levels=3, sub_levels=4, filters=64,
                       flow_convs=[3, 3, 3, 3], flow_filters=[32, 64, 128, 256])
RESNET50 = GapModelConfig(hidden_sizes=[256, 512, 1024, 2048], depths=[3, 4, 6, 3], embedding_size=64,
                          layer_type="bottleneck", head_width=512)


class RandomText:
    """Stand-in text encoder: fixed random token states of the right shape (text encoding is not timed)."""

    def __init__(self, tokens: int, dim: int):
        self.tokens, self.dim = tokens, dim

    def encode(self, prompts):
        g = torch.Generator().manual_seed(0)
        return torch.randn(len(prompts), self.tokens, self.dim, generator=g)


def build(args) -> Models:
    device = torch.device(args.device)
    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}[args.dtype]
    torch.manual_seed(0)
    if args.shape == "cogvideox-5b":
        gen, vae_cfg, film_cfg, gap_cfg, text_dim = GeneratorConfig(**COGVIDEOX_5B), COGVIDEOX_VAE, FILM_FULL, RESNET50, 4096
    else:
        gen = GeneratorConfig(num_attention_heads=args.heads, attention_head_dim=32, num_layers=args.layers,
                              time_embed_dim=64, max_text_tokens=32)
        vae_cfg, film_cfg, gap_cfg, text_dim = VaeConfig(), FilmConfig(), GapModelConfig(), 384
    vae = build_vae(vae_cfg).to(device, dtype).eval()
    f = 2 ** (len(vae_cfg.block_out_channels) - 1)
    transformer = build_transformer(gen, vae_cfg.latent_channels, text_dim, args.height, args.width, 81, f)
    transformer = transformer.to(device, dtype).eval()
    pipeline = make_pipeline(vae, transformer, build_scheduler(gen))
    pipeline.set_progress_bar_config(disable=True)
    gap = GapEstimator(gap_cfg).to(device, dtype).eval()
    film = FILM(film_cfg).to(device, dtype).eval()
    return Models(pipeline, RandomText(gen.max_text_tokens, text_dim), gap, film, device)


def one_rollout(models: Models, k: int, cfg: RolloutConfig, size) -> dict:
    dtype = next(models.film.parameters()).dtype
    first = torch.rand(1, 3, *size, dtype=dtype) * 2 - 1
    sync = (lambda: torch.cuda.synchronize()) if models.device.type == "cuda" else (lambda: None)
    sync()
    t0 = time.perf_counter()
    keyframes = generate_keyframes(models, first, ["pick up the red cube"], k, cfg, [0]).to(dtype)
    sync()
    t1 = time.perf_counter()
    if k < 81:
        gaps = predict_gaps(models, keyframes, 81)
        sync()
        t2 = time.perf_counter()
        fill(models, keyframes, gaps)
    else:
        t2 = t1
    sync()
    t3 = time.perf_counter()
    return {"generate": t1 - t0, "gap": t2 - t1, "interpolate": t3 - t2, "total": t3 - t0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", choices=["tiny", "cogvideox-5b"], default="tiny")
    parser.add_argument("--size", type=int, default=64, help="square frames (tiny shape)")
    parser.add_argument("--height", type=int, default=None)
    parser.add_argument("--width", type=int, default=None)
    parser.add_argument("--layers", type=int, default=4)
    parser.add_argument("--heads", type=int, default=4)
    parser.add_argument("--steps", type=int, default=20, help="denoising steps")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", choices=["fp32", "bf16", "fp16"], default="fp32")
    args = parser.parse_args()
    args.height = args.height or (768 if args.shape == "cogvideox-5b" else args.size)
    args.width = args.width or (1360 if args.shape == "cogvideox-5b" else args.size)
    models = build(args)
    cfg = RolloutConfig(num_inference_steps=args.steps, guidance_scale=1.0)
    size = (args.height, args.width)
    results = {}
    for k in (9, 17, 33, 81):
        one_rollout(models, k, cfg, size)  # warm-up (excluded, as in the paper)
        runs = [one_rollout(models, k, cfg, size) for _ in range(args.repeats)]
        results[k] = {c: float(np.mean([r[c] for r in runs])) for c in runs[0]}
        r = results[k]
        print(f"K={k:2d}: total {r['total']:.3f} s (generate {r['generate']:.3f}, gaps {r['gap']:.4f}, "
              f"interpolate {r['interpolate']:.3f}) over {args.repeats} runs", flush=True)
    base = results[81]["total"]
    print(f"\n{args.shape} {args.height}x{args.width}, {args.steps} steps, {args.device} {args.dtype}; "
          f"frame-to-frame {base:.3f} s per episode")
    for k, name in ((9, "KeyWorld-10"), (17, "KeyWorld-20"), (33, "KeyWorld-40")):
        r = results[k]
        share = (r["gap"] + r["interpolate"]) / r["total"]
        print(f"{name}: {base / r['total']:.2f}x faster than frame-to-frame; gap estimation + interpolation "
              f"{100 * share:.1f}% of its time; per denoising step {r['generate'] / args.steps * 1000:.1f} ms")


if __name__ == "__main__":
    main()
