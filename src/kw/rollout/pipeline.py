"""The world model at inference (paper section 3.5): :class:`KeyWorld` holds the four trained models, loaded once,
and :meth:`KeyWorld.imagine` turns instructions and first frames into videos. The ``rollout`` stage and ``kw
predict`` both run through it.

``imagine``, as diffusers' pipelines number their steps:
1. **key frames**: ``CogVideoXImageToVideoPipeline`` generates the K-frame key-frame clip from the first frame and
   the instruction (seeded per episode);
2. **the given first frame**: key frame 0 of the video is the user's frame itself (the generator's own copy of it
   is kept in ``Imagined.keyframes``, where ``first_frame_psnr`` measures it);
3. **gaps**: the gap estimator predicts the K-1 gaps between consecutive key frames, normalised to integers summing
   to F-1 (``kw.gaps.model.normalise_gaps``); Uniform key frames know theirs and skip it;
4. **interpolation**: FILM fills ``gap - 1`` frames between each pair, time-conditioned at ``k / gap``; each key
   frame is encoded once and each pair's flows computed once (:func:`kw.interp.film.interpolate_pairs`).
At K = F (frame-to-frame) steps 3 and 4 are skipped, as in the paper.

Each model is loaded by the code beside it (``kw.generator.vae.load_vae``, ``kw.generator.lora.load_generator``,
``kw.weights.load_weights`` for the gap estimator and FILM), in ``RolloutConfig.dtype``; every weight is checked
finite. Conventions: model tensors ``(B, 3, H, W)`` / ``(B, K, 3, H, W)`` in [-1, 1]; gaps ``(B, K-1) int64``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List

import numpy as np
import torch

from kw.config import structured
from kw.counting import weight_bytes
from kw.errors import InputError
from kw.gaps.config import GapModelConfig
from kw.gaps.model import GapEstimator, normalise_gaps
from kw.generator.config import GeneratorConfig, VaeConfig
from kw.interp.config import FilmConfig
from kw.interp.film import FILM, interpolate_pairs
from kw.rollout.config import RolloutConfig

log = logging.getLogger(__name__)
COMPONENTS = ("generate", "gap", "interpolate", "total")


def _config(folder: Path, cls):
    return structured(cls, json.loads((folder / "config.json").read_text()), "model", str(folder / "config.json"))


def synchronise(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA), so that wall-clock times measure it."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def with_given_first(keyframes: torch.Tensor, first: torch.Tensor) -> torch.Tensor:
    """Key frames ``(B, K, 3, H, W)`` with key frame 0 replaced by the given first frames ``(B, 3, H, W)``: the
    episode starts from the user's frame exactly, whatever the generator or the VAE made of it."""
    out = keyframes.clone()
    out[:, 0] = first.to(out.device, out.dtype)
    return out


@dataclass
class Imagined:
    """One batch's answer: key frames ``(B, K, 3, H, W)`` and video ``(B, F, 3, H, W)`` in [-1, 1], gaps
    ``(B, K-1)``, and the seconds each component took for the whole batch (keys of ``COMPONENTS``)."""

    keyframes: torch.Tensor
    gaps: np.ndarray
    video: torch.Tensor
    seconds: Dict[str, float]


@dataclass
class KeyWorld:
    """The four trained parts on one device: the I2V ``pipeline`` (generator transformer, VAE, scheduler), the
    ``text`` encoder (:class:`kw.generator.text.TextEncoder`), the ``gap`` estimator and ``film``."""

    pipeline: object  # CogVideoXImageToVideoPipeline
    text: object
    gap: GapEstimator
    film: FILM
    device: torch.device
    film_cfg: FilmConfig | None = None  # for counting FILM's memory (rollout.memory_gb)
    _chunks: Dict[tuple, int] = field(default_factory=dict, repr=False)  # FILM chunks counted, per shape

    @classmethod
    def load(
        cls,
        vae_dir: str | Path,
        generator_dir: str | Path,
        gap_dir: str | Path,
        interp_dir: str | Path,
        device: torch.device,
        cfg: RolloutConfig | None = None,
    ) -> "KeyWorld":
        """Every trained part from its model folder (each folder's config.json says how to rebuild it), in
        ``cfg.dtype``, the VAE tiled with ``cfg.vae_tiling``."""
        from kw.generator.lora import load_generator
        from kw.generator.model import build_scheduler, image_guided, make_pipeline
        from kw.generator.text import TextEncoder
        from kw.generator.vae import load_vae
        from kw.weights import check_finite, load_weights, loading

        cfg = cfg or RolloutConfig()
        dtype = cfg.torch_dtype
        with loading(generator_dir):
            gen_cfg = _config(Path(generator_dir), GeneratorConfig)
        with loading(vae_dir):
            vae = load_vae(vae_dir, _config(Path(vae_dir), VaeConfig)).to(device, dtype)
        check_finite(vae, vae_dir)
        if cfg.vae_tiling:
            if not hasattr(vae, "enable_tiling"):
                raise InputError(
                    f"rollout.vae_tiling=true: the VAE in {vae_dir} ({type(vae).__name__}) decodes "
                    "frame by frame and has no tiled decode; set rollout.vae_tiling=false"
                )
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
        pipeline = make_pipeline(
            vae,
            transformer,
            build_scheduler(gen_cfg),
            None if cfg.text_encoder_on_cpu else text,
            gen_cfg.image_conditioning,
            gen_cfg.residual,
        )
        pipeline.set_progress_bar_config(disable=True)
        with loading(gap_dir):
            gap = load_weights(gap_dir, GapEstimator(_config(Path(gap_dir), GapModelConfig)))
        gap = gap.to(device, dtype).eval()
        check_finite(gap, gap_dir)
        with loading(interp_dir):
            film_cfg = _config(Path(interp_dir), FilmConfig)
            film = load_weights(interp_dir, FILM(film_cfg)).to(device, dtype).eval()
        check_finite(film, interp_dir)
        return cls(pipeline, text, gap, film, device, film_cfg)

    @torch.no_grad()
    def imagine(
        self,
        first: torch.Tensor,
        prompts: List[str],
        seeds: List[int],
        k: int,
        frames: int,
        cfg: RolloutConfig,
        known_gaps: np.ndarray | None = None,
    ) -> Imagined:
        """The module docstring's four steps for a batch of first frames ``(B, 3, H, W)`` in [-1, 1] and their
        instructions: ``k`` key frames and a video of ``frames`` frames each. At K = F gaps and interpolation
        are skipped (0 s each); with ``known_gaps`` ``(K-1,)`` (Uniform) the gap estimator is not run (0 s)."""
        synchronise(self.device)
        t0 = time.perf_counter()
        # 1. key frames from the first frame and the instruction
        keyframes = self.generate_keyframes(first, prompts, k, cfg, seeds).cpu()  # (B, K, 3, H, W)
        synchronise(self.device)
        t1 = time.perf_counter()
        # 2. the video starts from the given frame itself
        given = with_given_first(keyframes, first)
        if k == frames:  # frame-to-frame: the key frames are the video
            return Imagined(
                keyframes,
                np.ones((len(prompts), k - 1), np.int64),
                given,
                dict(zip(COMPONENTS, (t1 - t0, 0.0, 0.0, t1 - t0))),
            )
        # 3. gaps between consecutive key frames
        gaps = self.gaps_for(given, frames, known_gaps)  # (B, K-1), each row summing to F-1
        synchronise(self.device)
        t2 = time.perf_counter() if known_gaps is None else t1
        # 4. FILM fills the frames between them
        video = self.fill(given, gaps, self.film_chunk(cfg, k, *keyframes.shape[-2:]))  # (B, F, 3, H, W)
        synchronise(self.device)
        t3 = time.perf_counter()
        return Imagined(keyframes, gaps, video, dict(zip(COMPONENTS, (t1 - t0, t2 - t1, t3 - t2, t3 - t0))))

    @torch.no_grad()
    def generate_keyframes(
        self, first: torch.Tensor, prompts: List[str], k: int, cfg: RolloutConfig, seeds: List[int]
    ) -> torch.Tensor:
        """``first (B, 3, H, W)`` in [-1, 1] -> key frames ``(B, K, 3, H, W)`` in [-1, 1]."""
        dtype = self.pipeline.transformer.dtype
        embeds = self.text.encode(prompts).to(self.device, dtype)  # (B, L, D)
        empty = self.text.encode([""]).to(self.device, dtype).expand(len(prompts), -1, -1)
        generators = [torch.Generator(device="cpu").manual_seed(s) for s in seeds]
        out = self.pipeline(
            image=((first.float() + 1) / 2).to(self.device, dtype),
            prompt_embeds=embeds,
            negative_prompt_embeds=empty,
            height=first.shape[-2],
            width=first.shape[-1],
            num_frames=k,
            num_inference_steps=cfg.num_inference_steps,
            guidance_scale=cfg.guidance_scale,
            generator=generators,
            output_type="pt",
        ).frames  # (B, K, 3, H, W) in [0, 1]
        return out.float() * 2 - 1

    @torch.no_grad()
    def reconstruct(self, clips: torch.Tensor) -> torch.Tensor:
        """``(B, K, 3, H, W)`` in [-1, 1] through the generator's VAE (posterior mode) and back, same shape."""
        from kw.generator.vae import decode_latents, encode_video

        vae = self.pipeline.vae
        x = clips.to(self.device, vae.dtype).permute(0, 2, 1, 3, 4)  # (B, 3, K, H, W), the VAE's layout
        return decode_latents(vae, encode_video(vae, x)).permute(0, 2, 1, 3, 4).float().cpu()

    @torch.no_grad()
    def predict_gaps(self, keyframes: torch.Tensor, frames: int) -> np.ndarray:
        """``(B, K, 3, H, W)`` -> integer gaps ``(B, K-1)`` summing to ``frames - 1`` per episode."""
        dtype = next(self.gap.parameters()).dtype
        raw = self.gap.consecutive(keyframes.to(self.device, dtype)).float().cpu().numpy()  # (B, K-1) real
        return np.stack([normalise_gaps(r, frames - 1) for r in raw])

    def gaps_for(self, keyframes: torch.Tensor, frames: int, known: np.ndarray | None) -> np.ndarray:
        """``(B, K-1)`` gaps of ``keyframes (B, K, 3, H, W)``: the ``known`` ones (Uniform, ``(K-1,)``) for every
        episode, else the gap estimator's (:meth:`predict_gaps`)."""
        if known is not None:
            return np.broadcast_to(known, (len(keyframes), len(known))).copy()
        return self.predict_gaps(keyframes, frames)

    @torch.no_grad()
    def fill(self, keyframes: torch.Tensor, gaps: np.ndarray, chunk: int = 64) -> torch.Tensor:
        """Key frames ``(B, K, 3, H, W)`` + gaps ``(B, K-1)`` -> full videos ``(B, F, 3, H, W)``. FILM encodes each
        key frame once, computes each pair's flows once, and warps + fuses the in-between frames ``chunk`` at a
        time (``rollout.interp_chunk``; :func:`kw.interp.film.interpolate_pairs`)."""
        b, k = keyframes.shape[:2]
        positions = np.concatenate([np.zeros((b, 1), np.int64), np.cumsum(gaps, axis=1)], axis=1)  # (B, K)
        frames = int(positions[0, -1]) + 1
        video = torch.empty(b, frames, *keyframes.shape[2:])  # (B, F, 3, H, W)
        pairs, times, slots = [], [], []  # per in-between frame: its key-frame pair, its time, where it goes
        for e in range(b):
            video[e, positions[e]] = keyframes[e].float().cpu()
            for p in range(k - 1):
                for j in range(1, int(gaps[e, p])):
                    pairs.append((e * k + p, e * k + p + 1))
                    times.append(j / gaps[e, p])
                    slots.append((e, positions[e, p] + j))
        if slots:
            dtype = next(self.film.parameters()).dtype
            flat = keyframes.reshape(b * k, *keyframes.shape[2:]).to(self.device, dtype)  # (B*K, 3, H, W)
            out = (
                interpolate_pairs(
                    self.film, flat, torch.tensor(pairs, dtype=torch.int64), torch.tensor(times, dtype=dtype), chunk
                )
                .float()
                .cpu()
            )  # (pairs, 3, H, W)
            for (e, f), frame in zip(slots, out):
                video[e, f] = frame
        return video

    def film_chunk(self, cfg: RolloutConfig, k: int, height: int, width: int) -> int:
        """FILM's chunk for K key frames of ``height x width``: ``cfg.interp_chunk``, or with ``cfg.memory_gb`` the
        largest power of 2 up to it whose counted peak fits beside the other models' resident weights
        (:mod:`kw.interp.memory`; counted once per shape)."""
        if not cfg.memory_gb or self.film_cfg is None:
            return cfg.interp_chunk
        others = self.resident_weight_bytes(film=False)
        key = (k, height, width, cfg.memory_gb, cfg.interp_chunk, cfg.dtype, others)
        if key not in self._chunks:
            from kw.interp.memory import count_film

            cost = count_film(self.film_cfg, height, width, cfg.torch_dtype)
            budget = int(cfg.memory_gb * 1e9) - others  # the other models stay on the device while FILM runs
            chunk = cost.chunk_for(k, budget, cfg.interp_chunk)
            if cost.peak(k, chunk) > budget:
                raise InputError(
                    f"rollout.memory_gb={cfg.memory_gb:g}: FILM needs {cost.peak(k, 1) / 1e9:.1f} GB "
                    f"for K={k} at {height}x{width} even one frame at a time, beside "
                    f"{others / 1e9:.1f} GB of the other models' weights; raise it (or set "
                    "rollout.text_encoder_on_cpu=true)"
                )
            log.info(
                "FILM chunk %d for K=%d at %dx%d: counted peak %.1f GB + %.1f GB of the other models' weights, "
                "of rollout.memory_gb=%g",
                chunk,
                k,
                height,
                width,
                cost.peak(k, chunk) / 1e9,
                others / 1e9,
                cfg.memory_gb,
            )
            self._chunks[key] = chunk
        return self._chunks[key]

    def resident_weight_bytes(self, film: bool = True) -> int:
        """Bytes of the weights held on the device for the whole rollout: the transformer, the VAE, the gap
        estimator, FILM (unless ``film`` is false) and the text encoder unless it runs on the CPU."""
        modules = [
            getattr(self.pipeline, "transformer", None),
            getattr(self.pipeline, "vae", None),
            self.gap,
            self.film if film else None,
            getattr(self.text, "model", None),
        ]
        return weight_bytes(
            [
                m
                for m in modules
                if isinstance(m, torch.nn.Module) and any(p.device.type == self.device.type for p in m.parameters())
            ]
        )
