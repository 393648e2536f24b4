"""Training steps of the key-frame generator at a given shape, through the project's training loop: seconds per
step and peak accelerator memory, for full fine-tuning or LoRA, plain or under ``accelerate launch`` (ZeRO-2).

The transformer has random weights (cost and memory do not depend on them); inputs are random latents of the
shape a K-key-frame clip has at that frame size, with the prompt's token states, and the loss is a mean square
error on the transformer's output, so what is measured is the transformer's forward and backward, the optimizer,
and the loop around them (DeepSpeed's micro-batch and accumulation filled from the loop config).

    python benchmarks/generator_step.py                                   # toy shape, CPU
    python benchmarks/generator_step.py --shape profile --batch-size 8 --steps 10 --set head_channels=32
                                              # the generator params.yaml configures, one field changed
    python benchmarks/generator_step.py --shape cogvideox-5b --lora-rank 64 --dtype bf16     # one GPU
    accelerate launch --config_file conf/accelerate/deepspeed_zero2.yaml --num_processes 8 \\
        benchmarks/generator_step.py --shape cogvideox-5b --dtype bf16                     # ZeRO-2, full FT
"""

from __future__ import annotations

import argparse
import tempfile
import time
from types import SimpleNamespace

import torch
import yaml

from kw.config import ConfigError, load_section, read_params, structured

from kw.generator.config import GeneratorConfig, VaeConfig
from kw.generator.lora import add_lora, trainable_parameters
from kw.generator.model import build_scheduler, build_transformer, latent_geometry, make_pipeline, pad_for_patch_t
from kw.generator.vae import build_vae, encode_video
from kw.training.config import LoopConfig
from kw.training.loop import fit

SHAPES = {  # generator config, text width, frame size, key frames
    "tiny": (
        dict(
            num_attention_heads=2,
            attention_head_dim=16,
            num_layers=2,
            time_embed_dim=16,
            patch_size_t=2,
            ofs_embedding=True,
            max_text_tokens=16,
        ),
        32,
        (64, 112),
        17,
    ),
    "cogvideox-5b": (
        dict(
            num_attention_heads=48,
            attention_head_dim=64,
            num_layers=42,
            time_embed_dim=512,
            patch_size_t=2,
            ofs_embedding=True,
            max_text_tokens=226,
            gradient_checkpointing=True,
        ),
        4096,
        (768, 1360),
        17,
    ),
}
LATENT_CHANNELS = 16  # CogVideoX's
PROFILE_TEXT_DIM = 384  # MiniLM's, the tiny profile's text encoder


def profile_shape(overrides: list, keyframes: int) -> tuple:
    """The generator and VAE ``params.yaml`` configures (``train_generator.model``, ``train_vae.model``, the
    frame size of ``prepare``), with ``overrides`` (``field=value``, YAML values) on the generator's fields, and the
    latent shape ``(T', 2C, h, w)`` of a ``keyframes``-frame clip: what ``train_generator`` trains."""
    params = read_params()
    section = dict(params["train_generator"]["model"])
    for item in overrides:
        name, sep, value = item.partition("=")
        if not sep or name not in section:
            raise SystemExit(f"--set {item!r}: expected field=value, field one of train_generator.model's")
        section[name] = yaml.safe_load(value)
    try:  # checked as the stage checks it on load
        cfg = structured(GeneratorConfig, section, "train_generator", "params.yaml --set")
    except ConfigError as err:
        raise SystemExit(str(err)) from None
    vae_cfg = load_section(VaeConfig, "train_vae.model")
    if vae_cfg.pretrained:
        raise SystemExit("--shape profile: train_vae.model.pretrained is set; use --shape cogvideox-5b for that size")
    height, width = (params["prepare"][k] for k in ("height", "width"))
    vae = build_vae(vae_cfg)
    with torch.no_grad():
        latents = pad_for_patch_t(encode_video(vae, torch.zeros(1, 3, keyframes, height, width)), cfg.patch_size_t)
    _, _, channels, h, w = latents.shape
    return cfg, vae, (latents.shape[1], 2 * channels, h, w), (height, width)


class RandomClips(torch.utils.data.Dataset):
    """``count`` samples of random latents and prompt token states of the given shapes (seeded by index)."""

    def __init__(self, count: int, latent_shape: tuple, text_shape: tuple):
        self.count, self.latent_shape, self.text_shape = count, latent_shape, text_shape

    def __len__(self):
        return self.count

    def __getitem__(self, i):
        g = torch.Generator().manual_seed(i)
        return {
            "latents": torch.randn(self.latent_shape, generator=g),
            "text": torch.randn(self.text_shape, generator=g),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shape", choices=sorted(SHAPES) + ["profile"], default="tiny")
    parser.add_argument("--set", action="append", default=[], help="profile: a generator field=value, repeatable")
    parser.add_argument("--keyframes", type=int, default=17, help="profile: key frames per clip")
    parser.add_argument("--lora-rank", type=int, default=0, help="0: full fine-tuning")
    parser.add_argument("--dtype", choices=["no", "bf16", "fp16"], default="no", help="mixed precision")
    parser.add_argument("--steps", type=int, default=3, help="steps run (the first is not timed)")
    parser.add_argument("--batch-size", type=int, default=0, help="global batch (0: one clip per process)")
    args = parser.parse_args()
    if args.set and args.shape != "profile":
        parser.error("--set changes the profile's generator: it needs --shape profile")

    from accelerate import PartialState

    state = PartialState()
    if args.shape == "profile":
        k, text_dim = args.keyframes, PROFILE_TEXT_DIM
        cfg, vae, latent_shape, (height, width) = profile_shape(args.set, k)
        spatial, _, _ = latent_geometry(vae, height, width, cfg.patch_size)
        torch.manual_seed(0)
        transformer = build_transformer(
            cfg, latent_shape[1] // 2, text_dim, height, width, k, spatial, latent_frames=latent_shape[0]
        )
    else:
        gen_kwargs, text_dim, (height, width), k = SHAPES[args.shape]
        cfg = GeneratorConfig(**gen_kwargs)
        vae = build_vae(VaeConfig(block_out_channels=[8, 8, 8, 8], latent_channels=LATENT_CHANNELS, norm_num_groups=4))
        torch.manual_seed(0)
        transformer = build_transformer(cfg, LATENT_CHANNELS, text_dim, height, width, k, 8)
        latent_frames = (k - 1) // 4 + 1 + 1  # CogVideoX 1.5: one latent frame repeated in front for patch_size_t 2
        latent_shape = (latent_frames, 2 * LATENT_CHANNELS, height // 8, width // 8)
    if args.lora_rank:
        base_dtype = "bfloat16" if args.dtype == "bf16" else "float16" if args.dtype == "fp16" else "float32"
        add_lora(
            transformer,
            SimpleNamespace(
                lora_rank=args.lora_rank,
                lora_alpha=0,
                lora_targets=["to_q", "to_k", "to_v", "to_out.0"],
                lora_base_dtype=base_dtype,
            ),
        )
    pipe = make_pipeline(vae, transformer, build_scheduler(cfg))
    rotary = pipe._prepare_rotary_positional_embeddings(height, width, latent_shape[0], state.device)

    calls = []  # when each step's forward starts: the first step (set-up, compilation) is not timed

    def loss_fn(model, batch):
        calls.append(time.perf_counter())
        x = batch["latents"]
        timestep = torch.full((x.shape[0],), 500, device=x.device)
        out = model(
            hidden_states=x,
            encoder_hidden_states=batch["text"],
            timestep=timestep,
            ofs=torch.full((x.shape[0],), 2.0, device=x.device) if cfg.ofs_embedding else None,
            image_rotary_emb=rotary,
            return_dict=False,
        )[0]
        return out.float().pow(2).mean()

    batch = args.batch_size or state.num_processes
    # one step more than run, so that the loop's final checkpoint (77 GB for ZeRO-2 at 5B) is never written
    loop = LoopConfig(
        steps=args.steps + 1,
        batch_size=batch,
        lr=1e-5,
        checkpoint_every=0,
        log_every=1,
        mixed_precision=args.dtype,
        keep_checkpoints=1,
    )
    data = RandomClips(batch * (args.steps + 1), latent_shape, (cfg.max_text_tokens, text_dim))
    if state.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    with tempfile.TemporaryDirectory() as ckpt:
        result = fit(
            transformer, loss_fn, data, loop, ckpt, "generator-step", desc="generator step", stop_after=args.steps
        )
    if state.device.type == "cuda":
        torch.cuda.synchronize()
    calls.append(time.perf_counter())
    durations = sorted(b - a for a, b in zip(calls[1:], calls[2:]))  # each timed step, forward to forward
    seconds = durations[len(durations) // 2] if durations else float("nan")  # the median: robust to a noisy step
    peak = torch.cuda.max_memory_allocated() / 2**30 if state.device.type == "cuda" else float("nan")
    if state.is_main_process:
        total = sum(p.numel() for p in transformer.parameters())
        print(
            f"shape {args.shape} {height}x{width} K={k} latents {latent_shape}, {state.num_processes} process(es), "
            f"{'LoRA rank ' + str(args.lora_rank) if args.lora_rank else 'full fine-tuning'}, mixed {args.dtype}: "
            f"{total / 1e9:.2f} B parameters ({trainable_parameters(transformer) / 1e6:.1f} M trainable), "
            f"{seconds:.2f} s/step (median after the first), peak memory {peak:.1f} GiB, "
            f"last loss {result.losses[-1]['loss']:.4g}"
        )


if __name__ == "__main__":
    main()
