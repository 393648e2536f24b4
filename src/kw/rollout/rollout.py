"""The rollout stage (paper section 3.5): every held-out episode through :class:`kw.rollout.pipeline.KeyWorld`, beside
the reference rows, into ``data/rollout/rollout.h5``.

For every held-out episode (in ``eval.h5`` order, capped by ``max_episodes``), in batches: ``KeyWorld.imagine``
from the episode's first frame and instruction (seeded per episode), then the rows it is compared with.
Reference rows that need no generator (:mod:`kw.rollout.references`): ``retrieval`` (the nearest training
episode's own key frames and positions, filled by FILM) and ``task_mean`` (the mean key frames of the task's
training episodes, where the task is seen). The *oracle key frames* row runs gaps and FILM on the ground-truth key
frames (the interpolator's ceiling); the *vae* row runs them on the ground-truth key frames after a VAE encode +
decode (the ceiling of anything the generator makes, since its frames come out of the same decoder). Uniform key
frames (``keyframes.selection=uniform``) know their gaps ("Uniform omits the gap prediction stage", paper section
4.4), so the estimator is not run and ``time_gap`` is 0.
Times per component are per episode (a batch's time divided by its size), measured after ``warmup_batches``
excluded batches, with CUDA synchronised. Under ``accelerate launch`` the episodes are split across processes; each
writes its own part file batch by batch and the main process merges them (:mod:`kw.rollout.parts`), so memory
does not grow with the number of episodes.
Conventions: videos ``(N, F, H, W, 3) uint8`` upright; model tensors ``(B, 3, H, W)`` in [-1, 1].
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Dict, Iterator, List

import numpy as np
import torch
from tqdm import tqdm

from kw.data.prepared_split import PreparedDataset
from kw.faults import fault_point
from kw.keyframes.selection import read_keyframes
from kw.rollout.config import RolloutConfig
from kw.rollout.pipeline import KeyWorld, with_given_first
from kw.rollout.references import TrainingMemory
from kw.visual.tensors import to_model, to_uint8

log = logging.getLogger(__name__)


def reference_rows(
    models: KeyWorld,
    memory: TrainingMemory,
    instructions: List[str],
    tasks: List[str],
    first: np.ndarray,
    frames: int,
    chunk: int,
) -> Dict[str, np.ndarray]:
    """The ``retrieval`` and ``task_mean`` rows (:mod:`kw.rollout.references`) of a batch of queries (instructions,
    task names, first frames ``(B, H, W, 3) uint8``): videos ``(B, F, H, W, 3) uint8`` filled by FILM between the
    references' key frames, the retrieved training episode, and ``task_mean_valid`` (False where the task is
    unseen: that row's video is then the retrieval's and is not scored)."""
    retrieved = [memory.retrieval(s, f) for s, f in zip(instructions, first)]
    means = [memory.task_mean(t, frames) for t in tasks]
    out: Dict[str, np.ndarray] = {
        "retrieval_episode": np.array([j for j, _ in retrieved], np.int64),
        "task_mean_valid": np.array([m is not None for m in means]),
    }
    for name, refs in (
        ("retrieval", [r for _, r in retrieved]),
        ("task_mean", [m or r for m, (_, r) in zip(means, retrieved)]),
    ):
        keys = torch.stack([to_model(r.keyframes) for r in refs])
        gaps = np.stack([np.diff(r.positions) for r in refs])
        out[name] = to_uint8(models.fill(keys, gaps, chunk))
    return out


def training_memory(models: KeyWorld, prepared_eval: Path, keyframes_eval: Path) -> TrainingMemory | None:
    """The training split beside ``eval.h5`` (``train.h5`` in the same folders) as a lookup table, or None when
    there is none (a folder with the eval split alone): then the reference rows are left out."""
    prepared, keys = Path(prepared_eval).with_name("train.h5"), Path(keyframes_eval).with_name("train.h5")
    if not (prepared.is_file() and keys.is_file()):
        log.warning("no %s beside %s: the retrieval and task_mean rows are left out", prepared.name, prepared_eval)
        return None
    return TrainingMemory(
        PreparedDataset(prepared), read_keyframes(keys).indices, lambda prompts: models.text.encode(prompts).numpy()
    )


def rollout(
    prepared_eval: str | Path,
    keyframes_eval: str | Path,
    models: KeyWorld,
    cfg: RolloutConfig,
    episodes: List[int],
    progress: bool = True,
) -> Iterator[Dict[str, np.ndarray]]:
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
        batches = [episodes[i : i + cfg.batch_size] for i in range(0, len(episodes), cfg.batch_size)]
        for b, batch in enumerate(tqdm(batches, desc="rollout", unit="batch", disable=not progress)):
            clips = np.stack([ds.frames(e) for e in batch])  # (B, F, H, W, 3)
            seeds = [int(np.random.default_rng([cfg.seed, e]).integers(2**62)) for e in batch]
            answer = models.imagine(
                to_model(clips[:, 0]), [instructions[e] for e in batch], seeds, k, frames, cfg, known
            )
            timed = b >= cfg.warmup_batches
            out = {
                f"time_{name}": np.full(len(batch), dt / len(batch) if timed else np.nan)
                for name, dt in answer.seconds.items()
            }
            out.update(
                episode=np.asarray(batch, np.int64),
                keyworld=to_uint8(answer.video),
                raw_keyframes=to_uint8(answer.keyframes),
                gaps=answer.gaps,
            )
            truth = torch.stack([to_model(clips[i, truth_keys[e]]) for i, e in enumerate(batch)])
            recon = with_given_first(models.reconstruct(truth), truth[:, 0])  # the VAE row starts from it too
            if keyframe_only:  # the oracle of frame-to-frame is the ground truth itself (and its VAE round trip)
                ones = np.ones((len(batch), k - 1), np.int64)
                out.update(oracle=clips, vae=to_uint8(recon), oracle_gaps=ones, vae_gaps=ones)
            else:
                oracle_gaps, vae_gaps = models.gaps_for(truth, frames, known), models.gaps_for(recon, frames, known)
                chunk = models.film_chunk(cfg, truth.shape[1], *truth.shape[-2:])
                out.update(
                    oracle=to_uint8(models.fill(truth, oracle_gaps, chunk)),
                    vae=to_uint8(models.fill(recon, vae_gaps, chunk)),
                    oracle_gaps=oracle_gaps,
                    vae_gaps=vae_gaps,
                )
            if memory is not None:
                out.update(
                    reference_rows(
                        models,
                        memory,
                        [instructions[e] for e in batch],
                        [tasks[e] for e in batch],
                        clips[:, 0],
                        frames,
                        models.film_chunk(cfg, k, *clips.shape[2:4]),
                    )
                )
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


def run(
    prepared_dir: str | Path,
    keyframes_dir: str | Path,
    model_dirs: Dict[str, str],
    out_dir: str | Path,
    cfg: RolloutConfig,
    parts_dir: str | Path,
) -> dict:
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
    models = KeyWorld.load(
        model_dirs["vae"], model_dirs["generator"], model_dirs["gap"], model_dirs["interp"], state.device, cfg
    )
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
            meta = {
                "episodes": len(f["episode"]),
                "keyframes": int(f["raw_keyframes"].shape[1]),
                "frames": int(f["keyworld"].shape[1]),
                "processes": state.num_processes,
                "device": str(state.device),
            }
        write_json(tmp / "meta.json", meta)
    for part in parts:
        part.unlink()
    return meta
