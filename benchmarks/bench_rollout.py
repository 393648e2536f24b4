"""Rollout cost of KeyWorld-10/20/40 against frame-to-frame with the same generator shape (paper Table 1), and a
cost model that explains it.

Cost does not depend on training, so every model has random weights. The tiny shape builds the models a profile
configures (``--profile``, default ``tiny``: the default run's VAE, transformer, gap estimator and FILM; ``--size``
changes the frame size); ``--shape cogvideox-5b`` builds CogVideoX1.5-5B's transformer and VAE, ResNet-50 and the
full FILM at 768x1360. For each key-frame count K (9, 17, 33, 81) the generator samples a K-frame clip, the gap
estimator predicts K-1 gaps and FILM fills the rest up to 81 frames; frame-to-frame (K = 81) samples all 81.
Everything runs in one process, one after the other, after one warm-up rollout per configuration.

Printed: time per component for each K and the speed-up over frame-to-frame (the paper: 5.68x at 20%,
interpolation under 7% of the total); then a least-squares cost model

- generator: ``a + b L + c L^2`` seconds, ``L`` = the transformer's sequence length at K (text + video tokens, read
  from its input); the ``L^2`` term is attention;
- interpolation: ``d (K - 1) + e (81 - K)``: FILM's encoding + flows once per key-frame pair, warp + fusion once per
  in-between frame;

with the speed-up it predicts beside the measured one (a fit to these very timings, for reading the components).
``--clock-check`` predicts the speed-ups without fitting: it counts each rollout's ops (:func:`kw.counting.count`)
and prices them by FLOPs alone and by a roofline whose rates are measured on microbenchmarks
(:func:`kw.counting.measure_machine`), against the fastest of the repeats. ``--interp per-frame`` runs a full FILM
forward for every in-between frame (the rollout before key-frame encodings and pair flows were reused) for a
before/after comparison.

    python benchmarks/bench_rollout.py                      # the tiny profile's models, 64x64, CPU
    python benchmarks/bench_rollout.py --size 128
    python benchmarks/bench_rollout.py --interp per-frame train_interp.model.filters=16 rollout.num_inference_steps=20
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
from kw.generator.vae import build_vae, spatial_factor
from kw.interp.config import FilmConfig
from kw.interp.film import FILM
from kw.rollout.config import RolloutConfig
from kw.rollout.pipeline import KeyWorld
from kw.counting import count, measure_machine
from kw.tools.paper_shape_costs import COGVIDEOX_5B
from kw.tools.paper_shape_costs import COGVIDEOX_VAE as COGVIDEOX_VAE_SHAPE
from kw.tools.params import compose_params, validate

FRAMES = 81
COGVIDEOX_VAE = VaeConfig(**COGVIDEOX_VAE_SHAPE)
FILM_FULL = FilmConfig(
    pyramid_levels=7,
    fusion_pyramid_levels=5,
    specialized_levels=3,
    sub_levels=4,
    filters=64,
    flow_convs=[3, 3, 3, 3],
    flow_filters=[32, 64, 128, 256],
)
RESNET50 = GapModelConfig(
    hidden_sizes=[256, 512, 1024, 2048], depths=[3, 4, 6, 3], embedding_size=64, layer_type="bottleneck", head_width=512
)


class RandomText:
    """Stand-in text encoder: fixed random token states of the right shape (text encoding is not timed)."""

    def __init__(self, tokens: int, dim: int):
        self.tokens, self.dim = tokens, dim

    def encode(self, prompts):
        g = torch.Generator().manual_seed(0)
        return torch.randn(len(prompts), self.tokens, self.dim, generator=g)


def configs(args):
    """(generator, vae, film, gap, text dim, rollout) configs of the chosen shape."""
    if args.shape == "cogvideox-5b":  # the full profile's rollout section: its steps, guidance, dtype, FILM budget
        overrides = ["profile=full", *args.override]
        full = validate(compose_params(overrides), " ".join(overrides))
        return GeneratorConfig(**COGVIDEOX_5B), COGVIDEOX_VAE, FILM_FULL, RESNET50, 4096, full.rollout
    overrides = [f"profile={args.profile}", *args.override]
    p = validate(compose_params(overrides), " ".join(overrides))
    gen = p.train_generator.model
    gen.pretrained = ""
    p.train_vae.model.pretrained = ""
    p.train_gap.model.pretrained = ""
    p.train_interp.model.weights = ""
    return gen, p.train_vae.model, p.train_interp.model, p.train_gap.model, 384, p.rollout


def build(args) -> tuple:
    device = torch.device(args.device)
    torch.manual_seed(0)
    gen, vae_cfg, film_cfg, gap_cfg, text_dim, rollout_cfg = configs(args)
    args.dtype = args.dtype or {"float32": "fp32", "bfloat16": "bf16", "float16": "fp16"}[rollout_cfg.dtype]
    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}[args.dtype]
    vae = build_vae(vae_cfg).to(device, dtype).eval()
    transformer = build_transformer(
        gen, vae_cfg.latent_channels, text_dim, args.height, args.width, FRAMES, spatial_factor(vae)
    )
    transformer = transformer.to(device, dtype).eval()
    pipeline = make_pipeline(
        vae, transformer, build_scheduler(gen), image_conditioning=gen.image_conditioning, residual=gen.residual
    )
    pipeline.set_progress_bar_config(disable=True)
    gap = GapEstimator(gap_cfg).to(device, dtype).eval()
    film = FILM(film_cfg).to(device, dtype).eval()
    return KeyWorld(pipeline, RandomText(gen.max_text_tokens, text_dim), gap, film, device, film_cfg), rollout_cfg


def per_frame_fill(models: KeyWorld, keyframes: torch.Tensor, gaps: np.ndarray, chunk: int) -> torch.Tensor:
    """The reference: one full FILM forward (features and flows included) per in-between frame."""
    b, k = keyframes.shape[:2]
    firsts, seconds, times = [], [], []
    for e in range(b):
        for p in range(k - 1):
            for j in range(1, int(gaps[e, p])):
                firsts.append(keyframes[e, p])
                seconds.append(keyframes[e, p + 1])
                times.append(j / gaps[e, p])
    dtype = next(models.film.parameters()).dtype
    out = [
        models.film(
            torch.stack(firsts[i : i + chunk]).to(models.device, dtype),
            torch.stack(seconds[i : i + chunk]).to(models.device, dtype),
            torch.tensor(times[i : i + chunk], dtype=dtype, device=models.device),
        )
        for i in range(0, len(times), chunk)
    ]
    return torch.cat(out)


def one_rollout(models: KeyWorld, k: int, cfg: RolloutConfig, size, interp: str) -> dict:
    dtype = next(models.film.parameters()).dtype
    first = torch.rand(1, 3, *size, dtype=dtype) * 2 - 1
    sync = (lambda: torch.cuda.synchronize()) if models.device.type == "cuda" else (lambda: None)
    with torch.no_grad():
        sync()
        t0 = time.perf_counter()
        keyframes = models.generate_keyframes(first, ["pick up the red cube"], k, cfg, [0]).to(dtype)
        sync()
        t1 = time.perf_counter()
        if k < FRAMES:
            gaps = models.predict_gaps(keyframes, FRAMES)
            sync()
            t2 = time.perf_counter()
            (KeyWorld.fill if interp == "cached" else per_frame_fill)(
                models, keyframes, gaps, models.film_chunk(cfg, k, *size)
            )
        else:
            t2 = t1
        sync()
        t3 = time.perf_counter()
    return {"generate": t1 - t0, "gap": t2 - t1, "interpolate": t3 - t2, "total": t3 - t0}


class _Measured(Exception):
    """Raised by the hook of :func:`sequence_length` once it has read the transformer's input: stops the rollout."""


def sequence_length(models: KeyWorld, k: int, cfg: RolloutConfig, size) -> int:
    """Tokens the transformer attends over at K key frames (text + video), read from its input once."""
    seen = {}
    gen = models.pipeline.transformer.config

    def hook(module, args, kwargs):
        x = kwargs["hidden_states"]  # (B, F_latent, C, h, w)
        frames = -(-x.shape[1] // (gen.patch_size_t or 1))
        seen["L"] = kwargs["encoder_hidden_states"].shape[1] + frames * (x.shape[3] // gen.patch_size) * (
            x.shape[4] // gen.patch_size
        )
        raise _Measured

    handle = models.pipeline.transformer.register_forward_pre_hook(hook, with_kwargs=True)
    try:
        one_rollout(models, k, RolloutConfig(num_inference_steps=1, guidance_scale=1.0), size, "cached")
    except _Measured:
        pass
    finally:
        handle.remove()
    return seen["L"]


def fit(columns: list, y: list) -> np.ndarray:
    return np.linalg.lstsq(np.array(columns, np.float64).T, np.array(y, np.float64), rcond=None)[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", choices=["tiny", "cogvideox-5b"], default="tiny")
    parser.add_argument("--profile", default="tiny", help="whose models the tiny shape builds (tiny, smoke)")
    parser.add_argument(
        "override", nargs="*", help="hydra overrides of that profile, e.g. train_interp.model.filters=16"
    )
    parser.add_argument("--size", type=int, default=64, help="square frames (tiny shape)")
    parser.add_argument("--height", type=int, default=None)
    parser.add_argument("--width", type=int, default=None)
    parser.add_argument("--steps", type=int, default=None, help="denoising steps (default: the profile's)")
    parser.add_argument("--interp", choices=["cached", "per-frame"], default="cached")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--dtype", choices=["fp32", "bf16", "fp16"], default=None, help="default: the profile's rollout.dtype"
    )
    parser.add_argument(
        "--clock-check",
        action="store_true",
        help="also count each rollout's FLOPs (kw.counting) and compare the speed-up they "
        "predict with the measured one",
    )
    args = parser.parse_args()
    args.height = args.height or (768 if args.shape == "cogvideox-5b" else args.size)
    args.width = args.width or (1360 if args.shape == "cogvideox-5b" else args.size)
    models, cfg = build(args)
    cfg.num_inference_steps = args.steps or cfg.num_inference_steps
    size = (args.height, args.width)
    ks = (9, 17, 33, FRAMES)
    results, fastest, tokens, counted = {}, {}, {}, {}
    if args.clock_check:  # the roofline's rates, from microbenchmarks in this process (not fitted to the rollouts)
        machine = measure_machine(args.device, next(models.film.parameters()).dtype)
    for k in ks:
        tokens[k] = sequence_length(models, k, cfg, size)
        if args.clock_check:  # on the real tensors: every op the timed run computes, with its FLOPs and bytes
            counted[k] = count(lambda: one_rollout(models, k, cfg, size, args.interp))
        one_rollout(models, k, cfg, size, args.interp)  # warm-up (excluded, as in the paper)
        runs = [one_rollout(models, k, cfg, size, args.interp) for _ in range(args.repeats)]
        results[k] = {c: float(np.mean([r[c] for r in runs])) for c in runs[0]}
        fastest[k] = min(r["total"] for r in runs)  # the clock check's: the least disturbed by other work
        r = results[k]
        print(
            f"K={k:2d}: L={tokens[k]:5d} tokens; total {r['total']:.3f} s (generate {r['generate']:.3f}, "
            f"gaps {r['gap']:.4f}, interpolate {r['interpolate']:.3f}) over {args.repeats} runs",
            flush=True,
        )

    L = np.array([tokens[k] for k in ks], np.float64)
    a, b, c = fit([np.ones_like(L), L, L**2], [results[k]["generate"] for k in ks])
    inter = [k for k in ks if k < FRAMES]
    d, e = fit([[k - 1 for k in inter], [FRAMES - k for k in inter]], [results[k]["interpolate"] for k in inter])
    gap = float(np.mean([results[k]["gap"] / (k - 1) for k in inter]))  # per pair
    model = {
        k: a
        + b * tokens[k]
        + c * tokens[k] ** 2
        + (0.0 if k == FRAMES else gap * (k - 1) + d * (k - 1) + e * (FRAMES - k))
        for k in ks
    }
    base = results[FRAMES]["total"]
    print(
        f"\n{args.shape} ({' '.join([args.profile, *args.override]) if args.shape == 'tiny' else 'full'}) "
        f"{args.height}x{args.width}, "
        f"{cfg.num_inference_steps} steps, {args.device} {args.dtype}, interpolation {args.interp}, "
        f"FILM chunk {models.film_chunk(cfg, 17, *size)} at K=17; frame-to-frame {base:.3f} s per episode"
    )
    print(
        f"cost model: generate = {a:.3g} + {b:.3g} L + {c:.3g} L^2 s; interpolate = {d:.3g} (K-1) + "
        f"{e:.3g} (81-K) s; gaps {gap:.3g} s per pair"
    )
    print(
        "| variant | K | tokens | generate s | gaps + interpolation s | share | speed-up measured | "
        "speed-up predicted |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for k, name in ((9, "KeyWorld-10"), (17, "KeyWorld-20"), (33, "KeyWorld-40"), (FRAMES, "frame-to-frame")):
        r = results[k]
        share = (r["gap"] + r["interpolate"]) / r["total"]
        print(
            f"| {name} | {k} | {tokens[k]} | {r['generate']:.3f} | {r['gap'] + r['interpolate']:.3f} | "
            f"{100 * share:.1f}% | {base / r['total']:.2f}x | {model[FRAMES] / model[k]:.2f}x |"
        )
    if args.clock_check:
        rates = ", ".join(
            f"{kind} {min(r) / 1e9:.0f}-{max(r) / 1e9:.0f}{' GB/s' if kind == 'memory' else ''}"
            for kind, (_, r) in machine.curves.items()
        )
        print(
            f"\nclock check: the speed-up over frame-to-frame predicted by the counted FLOPs alone (every op at one "
            f"rate) and by the counted roofline (each op's FLOPs at the rate measured for its kind and size, "
            f"GFLOP/s: "
            f"{rates}; or its bytes at the memory rate for its size, whichever is longer; plus "
            f"{machine.seconds_per_op * 1e6:.2f} us per op; rates from kw.counting.measure_machine's "
            f"microbenchmarks), against the measured one (the fastest of the repeats)"
        )
        print(
            "| variant | K | counted GFLOP | GB moved | ops | measured s | roofline s | FLOP speed-up | "
            "roofline speed-up | measured speed-up | measured / FLOP | measured / roofline |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        roofline = {k: machine.seconds(counted[k]) for k in ks}
        for k, name in ((9, "KeyWorld-10"), (17, "KeyWorld-20"), (33, "KeyWorld-40"), (FRAMES, "frame-to-frame")):
            c = counted[k]
            by_flops, by_roofline = counted[FRAMES].flops / c.flops, roofline[FRAMES] / roofline[k]
            measured = fastest[FRAMES] / fastest[k]
            print(
                f"| {name} | {k} | {c.flops / 1e9:.2f} | {c.bytes_moved / 1e9:.2f} | {c.ops} | "
                f"{fastest[k]:.3f} | {roofline[k]:.3f} | {by_flops:.2f}x | {by_roofline:.2f}x | "
                f"{measured:.2f}x | {measured / by_flops:.2f} | {measured / by_roofline:.2f} |"
            )


if __name__ == "__main__":
    main()
