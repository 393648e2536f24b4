"""How close a trained generator comes to a lookup table, in latent space, where one sampling step evaluates it.

On the default run's training clips (``data/prepared/train.h5``, their key frames, the run's VAE), each generator
folder given is called once at t = 999 (pure noise, as the first and only sampling step of the tiny profile) and
its x0 estimate of the residual latents is compared with

- the clips' own residual latents (the training loss at that level, one noise draw), and
- the mean residual of the clip's task (``task mean``: what memorising the tasks, not the episodes, would output).

Printed beside the floor that the task mean itself reaches (in sample and leaving the clip out), all as mean
squared errors per latent number. With ``--heldin``, the same on the seen-task suite's episodes
(``data/prepared/eval.h5``, suite ``libero_90_heldin``: new initial states), per latent frame, against the mean
residual of the episode's task in the training split: a generator above that row at every frame uses the first
frame in a way that does not carry over to new initial states. With ``--decode``, lookups of the task's training
episodes are decoded, filled by FILM at the task's mean key-frame positions and judged on those episodes: the task
mean in pixels (the ``task_mean`` row), in latents, and the episode's own first frame plus the task's mean change
(:func:`decoded_task_means`): whether a model that output them could move the right object. Run after
``dvc repro``:

    python benchmarks/generator_fit.py models/generator /tmp/kw-designs/<design>/model-2000 [--heldin] [--decode]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from kw.config import load_section
from kw.data.prepared_split import PreparedDataset
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.lora import load_generator
from kw.generator.model import OFS, GeneratorLoss, build_scheduler, cache_clips, make_pipeline
from kw.generator.text import TextEncoder
from kw.generator.vae import load_vae
from kw.training.samples import KeyframeClips


def split_latents(vae, cfg, split: str) -> tuple:
    """A prepared split's key-frame clips, task names ``(N,)``, suites ``(N,)`` and cached latents
    (:func:`kw.generator.model.cache_clips`, the conditioning noise drawn from seed 0)."""
    clips = KeyframeClips(f"data/prepared/{split}.h5", f"data/keyframes/{split}.h5")
    with PreparedDataset(f"data/prepared/{split}.h5") as ds:
        tasks, suites = np.array(ds.column("task")), np.array(ds.column("suite"))
    return clips, tasks, suites, cache_clips(vae, clips, cfg, 0, patch_size_t=cfg.patch_size_t)


def pure_noise_x0(
    folder,
    vae,
    cfg,
    noise: torch.Tensor,
    image_latents: torch.Tensor,
    prompts: torch.Tensor,
    height: int,
    width: int,
    batch: int = 16,
) -> torch.Tensor:
    """The x0 estimate ``(N, T', C, h, w)`` of the generator in ``folder`` at t = 999 (the tiny profile's one
    sampling step) from ``noise`` and the conditioning ``image_latents`` (both ``(N, T', C, h, w)``), prompt token
    states ``(N, L, D)``; frames of ``height`` x ``width`` pixels."""
    transformer = load_generator(folder).eval()
    pipe = make_pipeline(
        vae, transformer, build_scheduler(cfg), image_conditioning=cfg.image_conditioning, residual=cfg.residual
    )
    rotary = GeneratorLoss(pipe, cfg, prompts[0], height, width).rotary(noise.shape[1], "cpu")
    out = []
    with torch.no_grad():
        for s in range(0, len(noise), batch):
            rows = slice(s, s + batch)
            b = len(noise[rows])
            ofs = noise.new_full((b,), OFS) if transformer.config.ofs_embed_dim else None
            out.append(
                transformer(
                    hidden_states=torch.cat([noise[rows], image_latents[rows]], 2),
                    encoder_hidden_states=prompts[rows],
                    timestep=torch.full((b,), 999),
                    ofs=ofs,
                    image_rotary_emb=rotary,
                    return_dict=False,
                )[0]
            )
    return torch.cat(out)


SUITE = "libero_90_heldin"


def heldin_per_frame(folders, vae, cfg, train_tasks, train) -> None:
    """Print, per latent frame of the seen-task episodes, the residual energy, the task mean's squared error and
    each generator's (at t = 999)."""
    clips, tasks, suites, cache = split_latents(vae, cfg, "eval")
    rows = np.flatnonzero(suites == SUITE)
    train_residual = train["latent_mean"] - train["image_latents"]
    residual = (cache["latent_mean"] - cache["image_latents"])[rows]
    mean = torch.stack([train_residual[torch.from_numpy(train_tasks == tasks[i])].mean(0) for i in rows])
    prompts = TextEncoder(cfg.text_encoder, cfg.max_text_tokens, cfg.pretrained).encode(
        [clips.instructions[i] for i in rows]
    )
    torch.manual_seed(0)
    noise = torch.randn_like(residual)
    height, width = clips[0].shape[1:3]

    def per_frame(err: torch.Tensor) -> str:
        return " ".join(f"{v:.3f}" for v in err.square().mean((0, 2, 3, 4)).tolist())

    print(
        f"{len(rows)} seen-task episodes, per latent frame:\n  residual energy {per_frame(residual)}\n"
        f"  task mean       {per_frame(residual - mean)}"
    )
    for folder in folders:
        out = pure_noise_x0(folder, vae, cfg, noise, cache["image_latents"][rows], prompts, height, width)
        print(f"  {folder}: {per_frame(residual - out)}")


def decoded_task_means() -> None:
    """Judge the seen-task episodes against three lookups of their task's training episodes: the mean key frames in
    pixels (the ``task_mean`` row), the mean key-frame latents decoded, and the episode's own first-frame latent
    plus the mean change of the task's latents from their first frame (what a residual generator that learned only
    the task would output)."""
    from kw.evaluation.evaluate import judge_inputs, predicted_quality
    from kw.evaluation.judge import judge
    from kw.generator.vae import decode_latents, encode_video
    from kw.rollout.references import mean_positions
    from kw.rollout.pipeline import KeyWorld
    from kw.rollout.rollout import training_memory
    from kw.visual.tensors import to_model, to_uint8

    models = KeyWorld.load("models/vae", "models/generator", "models/gap", "models/interp", torch.device("cpu"))
    memory = training_memory(models, Path("data/prepared/eval.h5"), Path("data/keyframes/eval.h5"))
    vae = models.pipeline.vae

    def latents(frames: np.ndarray) -> torch.Tensor:  # (K, H, W, 3) uint8 -> (1, K, C, h, w)
        return encode_video(vae, to_model(frames)[None].permute(0, 2, 1, 3, 4))

    def frames_of(latent: torch.Tensor) -> torch.Tensor:  # (1, K, C, h, w) -> (K, 3, H, W)
        return decode_latents(vae, latent).permute(0, 2, 1, 3, 4)[0].float()

    scores = {"task mean in pixels": [], "task mean in latents": [], "first frame + the task's mean change": []}
    with PreparedDataset("data/prepared/eval.h5") as ds, torch.no_grad():
        suites, tasks = ds.column("suite"), ds.column("task")
        for e in [i for i, s in enumerate(suites) if s == SUITE]:
            ep, truth = ds[e], ds.frames(e)
            same = [i for i, t in enumerate(memory.tasks) if t == tasks[e]]
            gaps = np.diff(mean_positions(memory.keys[same], len(truth)))[None]
            train = torch.stack([latents(memory.ds.frames(i)[memory.keys[i]]) for i in same])  # (M, 1, K, C, h, w)
            change = (train - train[:, :, :1]).mean(0)
            keys = [
                to_model(memory.task_mean(tasks[e], len(truth)).keyframes),
                frames_of(train.mean(0)),
                frames_of(latents(truth[:1]) + change),
            ]
            inputs = judge_inputs(Path("data/raw"), ep.source, ep.demo, ep.steps, truth.shape[1:3])
            for name, k in zip(scores, keys):
                video = to_uint8(models.fill(k[None], gaps, 64))[0]
                verdict = judge(video, inputs["cubes"], inputs["start"], inputs["targets"], inputs["dest"], truth[0])
                scores[name].append((float(verdict.correct), predicted_quality(video, truth)["psnr"]))
    for name, rows in scores.items():
        right, psnr = np.array(rows).T
        print(
            f"{name}, FILM: object accuracy {right.mean():.3f} ({int(right.sum())} of {len(right)}), "
            f"PSNR {psnr.mean():.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("generators", nargs="+", help="generator model folders (train_generator's output)")
    parser.add_argument("--heldin", action="store_true", help="also per latent frame on the seen-task episodes")
    parser.add_argument("--decode", action="store_true", help="also judge the task mean decoded from latents")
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
    print(
        f"{len(tasks)} training clips: residual energy {residual.square().mean():.4f}; task mean in sample "
        f"{(residual - mean).square().mean():.4f}, leaving the clip out {(residual - left_out).square().mean():.4f}"
    )
    prompts = TextEncoder(cfg.text_encoder, cfg.max_text_tokens, cfg.pretrained).encode(clips.instructions)
    torch.manual_seed(0)
    noise = torch.randn_like(residual)
    height, width = clips[0].shape[1:3]
    for folder in args.generators:
        out = pure_noise_x0(folder, vae, cfg, noise, cache["image_latents"], prompts, height, width)
        print(
            f"{folder}: to the clips {(residual - out).square().mean():.4f}, to the task mean "
            f"{(mean - out).square().mean():.4f}"
        )
    if args.heldin:
        heldin_per_frame(args.generators, vae, cfg, tasks, cache)
    if args.decode:
        decoded_task_means()


if __name__ == "__main__":
    main()
