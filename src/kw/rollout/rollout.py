"""Rollout (paper section 3.5): instruction + first frame -> key frames -> gaps -> in-between frames -> F frames.

For every held-out episode (in ``eval.h5`` order, capped by ``max_episodes``), in batches:
1. **key frames**: ``CogVideoXImageToVideoPipeline`` generates the K-frame key-frame clip from the episode's first
   frame and instruction (seeded per episode);
2. **gaps**: the gap estimator predicts the K-1 gaps between consecutive generated key frames, normalised to
   integers summing to F-1 (``kw.gaps.model.normalise_gaps``);
3. **interpolation**: FILM fills ``gap - 1`` frames between each pair, time-conditioned at ``k / gap``; each key
   frame is encoded once and each pair's flows computed once (:func:`kw.interp.film.interpolate_pairs`).
At K = F (``keyframe_ratio=1.0``, frame-to-frame) steps 2 and 3 are skipped, as in the paper. Uniform key frames
(``keyframes.selection=uniform``) skip step 2: their gaps are known in advance ("Uniform omits the gap prediction
stage", paper section 4.4), so the estimator is not run and ``time_gap`` is 0.

Reference rows that need no generator (:mod:`kw.rollout.references`): ``retrieval`` (the nearest training
episode's own key frames and positions, filled by FILM) and ``task_mean`` (the mean key frames of the task's training
episodes, where the task is seen). The *oracle key frames* reference row runs steps 2-3 on the ground-truth key frames (the interpolator's ceiling);
the *vae* row runs them on the ground-truth key frames after a VAE encode + decode (the ceiling of anything the
generator makes, since its frames come out of the same decoder).
Times per component are per episode (a batch's time divided by its size), measured after ``warmup_batches``
excluded batches, with CUDA synchronised. Under ``accelerate launch`` the episodes are split across processes; each
writes its own part file batch by batch and the main process merges them (:mod:`kw.rollout.parts`), so memory
does not grow with the number of episodes.
Conventions: videos ``(N, F, H, W, 3) uint8`` upright; model tensors ``(B, 3, H, W)`` in [-1, 1].
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, List

import numpy as np
import torch
from tqdm import tqdm

from kw.config import structured
from kw.counting import weight_bytes
from kw.errors import InputError
from kw.data.prepared_split import PreparedDataset
from kw.faults import fault_point
from kw.gaps.config import GapModelConfig
from kw.gaps.model import GapEstimator, normalise_gaps
from kw.generator.config import GeneratorConfig, VaeConfig
from kw.interp.config import FilmConfig
from kw.interp.film import FILM, interpolate_pairs
from kw.keyframes.selection import read_keyframes
from kw.rollout.config import RolloutConfig
from kw.rollout.references import TrainingMemory
from kw.training.samples import to_model, to_uint8

log = logging.getLogger(__name__)
COMPONENTS = ("generate", "gap", "interpolate", "total")


@dataclass
class Models:
    pipeline: object  # CogVideoXImageToVideoPipeline
    text: object  # kw.generator.text.TextEncoder
    gap: GapEstimator
    film: FILM
    device: torch.device
    film_cfg: FilmConfig | None = None  # for counting FILM's memory (rollout.memory_gb)


def _config(folder: Path, cls):
    return structured(cls, json.loads((folder / "config.json").read_text()), "model", str(folder / "config.json"))


def load_models(vae_dir: str | Path, generator_dir: str | Path, gap_dir: str | Path, interp_dir: str | Path,
                device: torch.device, cfg: RolloutConfig | None = None) -> Models:
    """Every trained part, from its model folder (each folder's config.json says how to rebuild it), in
    ``cfg.dtype``, the VAE tiled with ``cfg.vae_tiling``."""
    cfg = cfg or RolloutConfig()
    dtype = cfg.torch_dtype
    from kw.generator.model import build_scheduler, image_guided, make_pipeline
    from kw.generator.text import TextEncoder
    from kw.generator.lora import load_generator
    from kw.generator.train import load_vae
    from kw.training.run import load_weights
    from kw.weights import check_finite, loading

    with loading(generator_dir):
        gen_cfg = _config(Path(generator_dir), GeneratorConfig)
    with loading(vae_dir):
        vae = load_vae(vae_dir, _config(Path(vae_dir), VaeConfig)).to(device, dtype)
    check_finite(vae, vae_dir)
    if cfg.vae_tiling:
        if not hasattr(vae, "enable_tiling"):
            raise InputError(f"rollout.vae_tiling=true: the VAE in {vae_dir} ({type(vae).__name__}) decodes frame by "
                             "frame and has no tiled decode; set rollout.vae_tiling=false")
        vae.enable_tiling()
        vae.enable_slicing()
    with loading(generator_dir):
        transformer = load_generator(generator_dir).to(device, dtype)
    check_finite(transformer, generator_dir)
    transformer = image_guided(transformer, cfg.image_guidance, gen_cfg.image_dropout, str(generator_dir))
    text_device = torch.device("cpu") if cfg.text_encoder_on_cpu else device
    text = TextEncoder(gen_cfg.text_encoder, gen_cfg.max_text_tokens, gen_cfg.pretrained, text_device)
    text.model.to(dtype)
    # the pipeline is always given prompt embeddings; a text encoder on the CPU stays out of it, since diffusers
    # takes the execution device from its first module
    pipeline = make_pipeline(vae, transformer, build_scheduler(gen_cfg), None if cfg.text_encoder_on_cpu else text,
                             gen_cfg.image_conditioning, gen_cfg.residual)
    pipeline.set_progress_bar_config(disable=True)
    with loading(gap_dir):
        gap = load_weights(gap_dir, GapEstimator(_config(Path(gap_dir), GapModelConfig))).to(device, dtype).eval()
    check_finite(gap, gap_dir)
    with loading(interp_dir):
        film_cfg = _config(Path(interp_dir), FilmConfig)
        film = load_weights(interp_dir, FILM(film_cfg)).to(device, dtype).eval()
    check_finite(film, interp_dir)
    return Models(pipeline, text, gap, film, device, film_cfg)


def synchronise(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA), so that wall-clock times measure it."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@torch.no_grad()
def generate_keyframes(models: Models, first: torch.Tensor, prompts: List[str], k: int, cfg: RolloutConfig,
                       seeds: List[int]) -> torch.Tensor:
    """``first (B, 3, H, W)`` in [-1, 1] -> key frames ``(B, K, 3, H, W)`` in [-1, 1]."""
    device, dtype = models.device, models.pipeline.transformer.dtype
    embeds = models.text.encode(prompts).to(device, dtype)
    empty = models.text.encode([""]).to(device, dtype).expand(len(prompts), -1, -1)
    generators = [torch.Generator(device="cpu").manual_seed(s) for s in seeds]
    out = models.pipeline(image=((first.float() + 1) / 2).to(device, dtype), prompt_embeds=embeds, negative_prompt_embeds=empty,
                          height=first.shape[-2], width=first.shape[-1], num_frames=k,
                          num_inference_steps=cfg.num_inference_steps, guidance_scale=cfg.guidance_scale,
                          generator=generators, output_type="pt").frames  # (B, K, 3, H, W) in [0, 1]
    return out.float() * 2 - 1


@torch.no_grad()
def reconstruct(models: Models, clips: torch.Tensor) -> torch.Tensor:
    """``(B, K, 3, H, W)`` in [-1, 1] through the generator's VAE (posterior mode) and back, same shape."""
    from kw.generator.vae import decode_latents, encode_video

    vae = models.pipeline.vae
    x = clips.to(models.device, vae.dtype).permute(0, 2, 1, 3, 4)  # (B, 3, K, H, W)
    return decode_latents(vae, encode_video(vae, x)).permute(0, 2, 1, 3, 4).float().cpu()


@torch.no_grad()
def predict_gaps(models: Models, keyframes: torch.Tensor, frames: int) -> np.ndarray:
    """``(B, K, 3, H, W)`` -> integer gaps ``(B, K-1)`` summing to ``frames - 1`` per episode."""
    dtype = next(models.gap.parameters()).dtype
    raw = models.gap.consecutive(keyframes.to(models.device, dtype)).float().cpu().numpy()
    return np.stack([normalise_gaps(r, frames - 1) for r in raw])


@torch.no_grad()
def fill(models: Models, keyframes: torch.Tensor, gaps: np.ndarray, chunk: int = 64) -> torch.Tensor:
    """Key frames ``(B, K, 3, H, W)`` + gaps ``(B, K-1)`` -> full videos ``(B, F, 3, H, W)``. FILM encodes each key
    frame once, computes each pair's flows once, and warps + fuses the in-between frames ``chunk`` at a time
    (``rollout.interp_chunk``; :func:`kw.interp.film.interpolate_pairs`)."""
    b, k = keyframes.shape[:2]
    positions = np.concatenate([np.zeros((b, 1), np.int64), np.cumsum(gaps, axis=1)], axis=1)  # (B, K)
    frames = int(positions[0, -1]) + 1
    video = torch.empty(b, frames, *keyframes.shape[2:])
    pairs, times, slots = [], [], []
    for e in range(b):
        video[e, positions[e]] = keyframes[e].float().cpu()
        for p in range(k - 1):
            for j in range(1, int(gaps[e, p])):
                pairs.append((e * k + p, e * k + p + 1))
                times.append(j / gaps[e, p])
                slots.append((e, positions[e, p] + j))
    if slots:
        dtype = next(models.film.parameters()).dtype
        out = interpolate_pairs(models.film, keyframes.reshape(b * k, *keyframes.shape[2:]).to(models.device, dtype),
                                torch.tensor(pairs, dtype=torch.int64), torch.tensor(times, dtype=dtype),
                                chunk).float().cpu()
        for (e, f), frame in zip(slots, out):
            video[e, f] = frame
    return video


def film_chunk(models: Models, cfg: RolloutConfig, k: int, height: int, width: int) -> int:
    """FILM's chunk for K key frames of ``height x width``: ``cfg.interp_chunk``, or with ``cfg.memory_gb`` the
    largest power of 2 up to it whose counted peak fits beside the other models' resident weights
    (:mod:`kw.interp.memory`; counted once per shape)."""
    if not cfg.memory_gb or models.film_cfg is None:
        return cfg.interp_chunk
    others = resident_weight_bytes(models, film=False)
    key = (k, height, width, cfg.memory_gb, cfg.interp_chunk, cfg.dtype, others)
    if key not in _chunks:
        from kw.interp.memory import count_film

        cost = count_film(models.film_cfg, height, width, cfg.torch_dtype)
        budget = int(cfg.memory_gb * 1e9) - others  # the other models stay on the device while FILM runs
        chunk = cost.chunk_for(k, budget, cfg.interp_chunk)
        if cost.peak(k, chunk) > budget:
            raise InputError(f"rollout.memory_gb={cfg.memory_gb:g}: FILM needs {cost.peak(k, 1) / 1e9:.1f} GB for "
                             f"K={k} at {height}x{width} even one frame at a time, beside {others / 1e9:.1f} GB of "
                             "the other models' weights; raise it (or set rollout.text_encoder_on_cpu=true)")
        log.info("FILM chunk %d for K=%d at %dx%d: counted peak %.1f GB + %.1f GB of the other models' weights, of "
                 "rollout.memory_gb=%g", chunk, k, height, width, cost.peak(k, chunk) / 1e9, others / 1e9,
                 cfg.memory_gb)
        _chunks[key] = chunk
    return _chunks[key]


_chunks: Dict[tuple, int] = {}


def resident_weight_bytes(models: Models, film: bool = True) -> int:
    """Bytes of the weights held on the rollout's device for the whole rollout: the transformer, the VAE, the gap
    estimator, FILM (unless ``film`` is false) and the text encoder unless it runs on the CPU."""
    modules = [getattr(models.pipeline, "transformer", None), getattr(models.pipeline, "vae", None), models.gap,
               models.film if film else None, getattr(models.text, "model", None)]
    return weight_bytes([m for m in modules if isinstance(m, torch.nn.Module) and any(
        p.device.type == models.device.type for p in m.parameters())])


def gaps_for(models: Models, keyframes: torch.Tensor, frames: int, known: np.ndarray | None) -> np.ndarray:
    """``(B, K-1)`` gaps of ``keyframes (B, K, 3, H, W)``: the ``known`` ones (Uniform, ``(K-1,)``) for every
    episode, else the gap estimator's (:func:`predict_gaps`)."""
    if known is not None:
        return np.broadcast_to(known, (len(keyframes), len(known))).copy()
    return predict_gaps(models, keyframes, frames)


@dataclass
class Imagined:
    """One batch's answer: key frames ``(B, K, 3, H, W)`` and video ``(B, F, 3, H, W)`` in [-1, 1], gaps
    ``(B, K-1)``, and the seconds each component took for the whole batch (keys of ``COMPONENTS``)."""

    keyframes: torch.Tensor
    gaps: np.ndarray
    video: torch.Tensor
    seconds: Dict[str, float]


def imagine(models: Models, first: torch.Tensor, prompts: List[str], seeds: List[int], k: int, frames: int,
            cfg: RolloutConfig, known_gaps: np.ndarray | None = None) -> Imagined:
    """Steps 1-3 for a batch of first frames ``(B, 3, H, W)`` in [-1, 1] and their instructions. The video starts
    from the given frame itself: key frame 0 is the conditioning frame, not the generator's reproduction of it,
    which is kept in ``Imagined.keyframes`` (``first_frame_psnr`` measures it). At K = F (frame-to-frame) gaps
    and interpolation are skipped (0 s each); with ``known_gaps`` (Uniform) the gap estimator is not run (0 s)."""
    synchronise(models.device)
    t0 = time.perf_counter()
    keyframes = generate_keyframes(models, first, prompts, k, cfg, seeds).cpu()  # (B, K, 3, H, W)
    synchronise(models.device)
    t1 = time.perf_counter()
    given = with_given_first(keyframes, first)
    if k == frames:
        video, gaps, t2, t3 = given, np.ones((len(prompts), k - 1), np.int64), t1, t1
    else:
        gaps = gaps_for(models, given, frames, known_gaps)
        synchronise(models.device)
        t2 = time.perf_counter() if known_gaps is None else t1
        video = fill(models, given, gaps, film_chunk(models, cfg, k, *keyframes.shape[-2:]))
        synchronise(models.device)
        t3 = time.perf_counter()
    return Imagined(keyframes, gaps, video, dict(zip(COMPONENTS, (t1 - t0, t2 - t1, t3 - t2, t3 - t0))))


def with_given_first(keyframes: torch.Tensor, first: torch.Tensor) -> torch.Tensor:
    """Key frames ``(B, K, 3, H, W)`` with key frame 0 replaced by the given first frames ``(B, 3, H, W)``: the
    episode starts from the user's frame exactly, whatever the generator or the VAE made of it."""
    out = keyframes.clone()
    out[:, 0] = first.to(out.device, out.dtype)
    return out


def reference_rows(models: Models, memory: TrainingMemory, instructions: List[str], tasks: List[str],
                   first: np.ndarray, frames: int, chunk: int) -> Dict[str, np.ndarray]:
    """The ``retrieval`` and ``task_mean`` rows (:mod:`kw.rollout.references`) of a batch of queries (instructions,
    task names, first frames ``(B, H, W, 3) uint8``): videos ``(B, F, H, W, 3) uint8`` filled by FILM between the
    references' key frames, the retrieved training episode, and ``task_mean_valid`` (False where the task is
    unseen: that row's video is then the retrieval's and is not scored)."""
    retrieved = [memory.retrieval(s, f) for s, f in zip(instructions, first)]
    means = [memory.task_mean(t, frames) for t in tasks]
    out: Dict[str, np.ndarray] = {"retrieval_episode": np.array([j for j, _ in retrieved], np.int64),
                                  "task_mean_valid": np.array([m is not None for m in means])}
    for name, refs in (("retrieval", [r for _, r in retrieved]),
                       ("task_mean", [m or r for m, (_, r) in zip(means, retrieved)])):
        keys = torch.stack([to_model(r.keyframes) for r in refs])
        gaps = np.stack([np.diff(r.positions) for r in refs])
        out[name] = to_uint8(fill(models, keys, gaps, chunk))
    return out


def training_memory(models: Models, prepared_eval: Path, keyframes_eval: Path) -> TrainingMemory | None:
    """The training split beside ``eval.h5`` (``train.h5`` in the same folders) as a lookup table, or None when
    there is none (a folder with the eval split alone): then the reference rows are left out."""
    prepared, keys = Path(prepared_eval).with_name("train.h5"), Path(keyframes_eval).with_name("train.h5")
    if not (prepared.is_file() and keys.is_file()):
        log.warning("no %s beside %s: the retrieval and task_mean rows are left out", prepared.name, prepared_eval)
        return None
    return TrainingMemory(PreparedDataset(prepared), read_keyframes(keys).indices,
                          lambda prompts: models.text.encode(prompts).numpy())


def rollout(prepared_eval: str | Path, keyframes_eval: str | Path, models: Models, cfg: RolloutConfig,
            episodes: List[int], progress: bool = True) -> Iterator[Dict[str, np.ndarray]]:
    """Roll out ``episodes`` (indices into ``eval.h5``) batch by batch; yields each batch's arrays for the rollout
    file (episodes on axis 0, keys as in :mod:`kw.rollout.parts`), so that no more than one batch is in memory."""
    memory = training_memory(models, Path(prepared_eval), Path(keyframes_eval))
    selection = read_keyframes(keyframes_eval)
    truth_keys, known = selection.indices, selection.known_gaps()
    k = truth_keys.shape[1]
    with PreparedDataset(prepared_eval) as ds:
        frames = ds.num_frames
        instructions, tasks = ds.column("instruction"), ds.column("task")
        keyframe_only = k == frames
        batches = [episodes[i:i + cfg.batch_size] for i in range(0, len(episodes), cfg.batch_size)]
        for b, batch in enumerate(tqdm(batches, desc="rollout", unit="batch", disable=not progress)):
            clips = np.stack([ds.frames(e) for e in batch])  # (B, F, H, W, 3)
            seeds = [int(np.random.default_rng([cfg.seed, e]).integers(2**62)) for e in batch]
            answer = imagine(models, to_model(clips[:, 0]), [instructions[e] for e in batch], seeds, k, frames, cfg,
                             known)
            timed = b >= cfg.warmup_batches
            out = {f"time_{name}": np.full(len(batch), dt / len(batch) if timed else np.nan)
                   for name, dt in answer.seconds.items()}
            out.update(episode=np.asarray(batch, np.int64), keyworld=to_uint8(answer.video),
                       raw_keyframes=to_uint8(answer.keyframes), gaps=answer.gaps)
            truth = torch.stack([to_model(clips[i, truth_keys[e]]) for i, e in enumerate(batch)])
            recon = with_given_first(reconstruct(models, truth), truth[:, 0])  # the VAE row starts from it too
            if keyframe_only:  # the oracle of frame-to-frame is the ground truth itself (and its VAE round trip)
                ones = np.ones((len(batch), k - 1), np.int64)
                out.update(oracle=clips, vae=to_uint8(recon), oracle_gaps=ones, vae_gaps=ones)
            else:
                oracle_gaps, vae_gaps = gaps_for(models, truth, frames, known), gaps_for(models, recon, frames, known)
                chunk = film_chunk(models, cfg, truth.shape[1], *truth.shape[-2:])
                out.update(oracle=to_uint8(fill(models, truth, oracle_gaps, chunk)),
                           vae=to_uint8(fill(models, recon, vae_gaps, chunk)),
                           oracle_gaps=oracle_gaps, vae_gaps=vae_gaps)
            if memory is not None:
                out.update(reference_rows(models, memory, [instructions[e] for e in batch], [tasks[e] for e in batch],
                                          clips[:, 0], frames, film_chunk(models, cfg, k, *clips.shape[2:4])))
            yield out
            fault_point("rollout.batch")


def select_episodes(suites: List[str], cfg: RolloutConfig) -> List[int]:
    """The episode indices to roll out: all, or ``max_episodes`` taken in turn from each suite (so that a capped
    run still covers every held-out suite), in file order."""
    if cfg.max_episodes == 0 or cfg.max_episodes >= len(suites):
        return list(range(len(suites)))
    by_suite: Dict[str, List[int]] = {}
    for i, s in enumerate(suites):
        by_suite.setdefault(s, []).append(i)
    chosen: List[int] = []
    queues = [list(v) for _, v in sorted(by_suite.items())]
    while len(chosen) < cfg.max_episodes:
        for q in queues:
            if q and len(chosen) < cfg.max_episodes:
                chosen.append(q.pop(0))
    return sorted(chosen)


def run(prepared_dir: str | Path, keyframes_dir: str | Path, model_dirs: Dict[str, str], out_dir: str | Path,
        cfg: RolloutConfig, parts_dir: str | Path) -> dict:
    """The rollout stage: every process rolls out its share into ``parts_dir/part-<rank>.h5``; the main one merges
    the parts into ``rollout.h5`` (:mod:`kw.rollout.parts`) and writes it with ``meta.json`` into ``out_dir``.
    The merged parts are removed (they are a copy of ``rollout.h5``). Videos to watch are the ``report`` stage's."""
    import h5py
    from accelerate import PartialState

    from kw.io import atomic_path, write_json
    from kw.rollout.parts import PartWriter, merge_parts

    state = PartialState()
    prepared, keyframes = Path(prepared_dir) / "eval.h5", Path(keyframes_dir) / "eval.h5"
    with PreparedDataset(prepared) as ds:
        episodes = select_episodes(ds.column("suite"), cfg)
    models = load_models(model_dirs["vae"], model_dirs["generator"], model_dirs["gap"], model_dirs["interp"],
                         state.device, cfg)
    parts = [Path(parts_dir) / f"part-{rank}.h5" for rank in range(state.num_processes)]
    with state.split_between_processes(episodes) as mine:
        with atomic_path(parts[state.process_index]) as tmp, PartWriter(tmp) as writer:
            for batch in rollout(prepared, keyframes, models, cfg, list(mine), progress=state.is_local_main_process):
                writer.append(batch)
    state.wait_for_everyone()
    if not state.is_main_process:
        return {}
    with atomic_path(out_dir, is_dir=True) as tmp:
        merge_parts(parts, tmp / "rollout.h5")
        with h5py.File(tmp / "rollout.h5", "r") as f:
            meta = {"episodes": len(f["episode"]), "keyframes": int(f["raw_keyframes"].shape[1]),
                    "frames": int(f["keyworld"].shape[1]), "processes": state.num_processes,
                    "device": str(state.device)}
        write_json(tmp / "meta.json", meta)
    for part in parts:
        part.unlink()
    return meta
