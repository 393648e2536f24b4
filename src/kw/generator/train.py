"""The two generator-side training stages: the tiny VAE (``train_vae``) and the key-frame generator
(``train_generator``), on top of ``kw.training.loop`` / ``kw.training.run``.

Model folders (diffusers' own format inside, so ``from_pretrained`` reads them):
``models/vae/vae/`` (``AutoencoderKLCogVideoX`` or ``PatchVAE``, per ``train_vae.model.kind``; absent when
``train_vae.model.pretrained`` points at a CogVideoX checkpoint, whose VAE is then used frozen) and
``models/generator/transformer/`` (``CogVideoXTransformer3DModel``; with LoRA ``models/generator/transformer_lora/``,
the adapter alone: ``kw.generator.lora``), each beside ``config.json`` / ``meta.json`` / ``loss.png``.
"""

from __future__ import annotations

import functools
import json
import logging
from pathlib import Path

import h5py
import numpy as np
import torch
from accelerate import PartialState

from kw.config import as_dict
from kw.data.cameras import project
from kw.data.prepared_split import PreparedDataset
from kw.errors import InputError
from kw.generator.config import TrainGeneratorConfig, TrainVaeConfig, VaeConfig
from kw.io import atomic_path, file_digest, write_json
from kw.generator.latent_cache import cache_key, disk_cache
from kw.generator.model import (
    CachedClips,
    GeneratorLoss,
    build_scheduler,
    build_transformer,
    cache_clips,
    encode_clip_batches,
    latent_geometry,
    make_pipeline,
    pad_for_patch_t,
)
from kw.generator.lora import load_generator, save_generator, trainable_parameters  # noqa: F401 (load_generator: API)
from kw.generator.text import TextEncoder
from kw.generator.vae import build_vae, encode_video, load_vae, set_latent_scale, vae_loss
from kw.training.loop import seed_everything, write_empty_live
from kw.training.run import code_digest, train_and_save
from kw.training.samples import EpisodeReader, KeyframeClips, VaeClips, mirrored
from kw.visual.tensors import to_model

log = logging.getLogger(__name__)


def sample_frames(prepared: Path, count: int, seed: int) -> np.ndarray:
    """``count`` frames drawn at random (with replacement) from a prepared split: ``(count, H, W, 3) uint8``."""
    reader = EpisodeReader(prepared)
    rng = np.random.default_rng([seed, count])
    episodes = rng.integers(0, reader.num_episodes, count)
    frames = rng.integers(0, reader.num_frames, count)
    order = np.argsort(episodes, kind="stable")  # one read per episode
    out = np.empty((count, *reader.frames(0).shape[1:]), np.uint8)
    for i in order:
        out[i] = reader.frames(int(episodes[i]))[frames[i]]
    return out


def _save_vae(folder: Path, vae, frames: np.ndarray) -> None:
    """Record the latent scale measured on ``frames`` (single-frame videos), then save in diffusers' layout."""
    videos = to_model(frames)[:, :, None]  # (N, 3, 1, H, W)
    was_training = vae.training
    factor = set_latent_scale(vae.eval(), videos)
    vae.train(was_training)
    log.info("train_vae: latent scaling factor %.4f", factor)
    vae.save_pretrained(folder / "vae")


def train_vae(
    prepared_dir: str | Path, out_dir: str | Path, checkpoint_dir: str | Path, live_dir: str | Path, cfg: TrainVaeConfig
) -> dict:
    """Train the small VAE on random clips of the training split (or record the pretrained one)."""
    if cfg.model.pretrained:
        with atomic_path(out_dir, is_dir=True) as tmp:
            write_json(tmp / "config.json", as_dict(cfg.model))
            write_json(tmp / "meta.json", {"stage": "train_vae", "pretrained": cfg.model.pretrained, "steps": 0})
        write_empty_live(live_dir)
        return {"steps": 0}
    prepared = Path(prepared_dir) / "train.h5"
    seed_everything(cfg.loop.seed)  # model initialisation
    vae = build_vae(cfg.model)
    frames = sample_frames(prepared, cfg.model.pca_frames, cfg.loop.seed)
    if cfg.model.kind == "patch":
        vae.fit_pca(frames.astype(np.float32) / 127.5 - 1)
    loss = functools.partial(vae_loss, kl_weight=cfg.model.kl_weight, mse_weight=cfg.model.mse_weight)
    result = train_and_save(
        "train_vae",
        vae,
        loss,
        VaeClips(prepared, cfg.model.clip_frames),
        cfg.model,
        cfg.loop,
        [prepared],
        out_dir,
        checkpoint_dir,
        live_dir,
        save=lambda folder, m: _save_vae(folder, m, frames),
    )
    return {"steps": result.steps, "final_loss": result.losses[-1]["loss"]}


def _latents(
    vae, clips: KeyframeClips, cfg: TrainGeneratorConfig, vae_cfg: VaeConfig, data: list, checkpoint_dir: str | Path
):
    """The clips' latents, in memory or in a keyed file beside the checkpoints (``cfg.latent_cache``)."""
    model = cfg.model
    if cfg.latent_cache == "memory":
        return cache_clips(vae, clips, model, cfg.loop.seed, patch_size_t=model.patch_size_t)
    batches = encode_clip_batches(vae, clips, model, cfg.loop.seed, patch_size_t=model.patch_size_t)
    # keyed by content: ``data`` holds the VAE's weights (the pretrained checkpoint's vae/ or train_vae's folder),
    # not their path, so a checkpoint replaced in place never reuses stale latents
    key = cache_key(
        {
            "data": {str(p): file_digest(p) for p in data},
            "noise": [model.image_noise_mean, model.image_noise_std],
            "patch_size_t": model.patch_size_t,
            "mirror": model.mirror_augment,
            "seed": cfg.loop.seed,
            "code": code_digest(),
        }
    )
    return disk_cache(checkpoint_dir, key, batches, len(clips))


def plan_targets(prepared: Path, indices: np.ndarray, patch_size_t: int) -> torch.Tensor:
    """The scene locator's targets (``kw.generator.locator``): ``(N, T', 3) float32``, the end effector's position
    ``states/ee_pos`` (metres) at each clip's key frames ``indices (N, K)``, padded in front as the latents are
    (:func:`pad_for_patch_t`) and standardised per axis over the split."""
    with PreparedDataset(prepared) as ds:
        if "ee_pos" not in ds.state_names:
            raise InputError(
                f"{prepared}: states/ee_pos: missing (train_generator.model.locator needs it; set it to 0)"
            )
        ee = ds.states("ee_pos")  # (N, F, 3)
    keyed = np.take_along_axis(ee, np.asarray(indices)[..., None], axis=1)  # (N, K, 3)
    keyed = (keyed - keyed.mean(axis=(0, 1))) / keyed.std(axis=(0, 1)).clip(1e-6)
    return pad_for_patch_t(torch.from_numpy(keyed.astype(np.float32)), patch_size_t)


def path_targets(
    prepared: Path, raw_root: Path, indices: np.ndarray, patch_size_t: int, camera: str = "agentview_rgb"
) -> torch.Tensor:
    """The path's targets (``kw.generator.locator``): ``(N, T', 2) float32``, where the end effector ``states/ee_pos``
    appears in the prepared image at each clip's key frames ``indices (N, K)``, in the locator's ``[-1, 1]`` image
    convention, projected by the camera record of each episode's raw file (``data.attrs["cameras"][camera]``) and
    padded in front as the latents are."""
    with PreparedDataset(prepared) as ds:
        if "ee_pos" not in ds.state_names:
            raise InputError(f"{prepared}: states/ee_pos: missing (train_generator.model.path needs it; set it off)")
        ee, sources = ds.states("ee_pos"), ds.column("source")  # (N, F, 3) metres
        height, width = ds.frame_shape[1:3]
    records: dict = {}
    for source in sorted(set(sources)):
        path = Path(raw_root) / source
        with h5py.File(path, "r") as f:
            cameras = json.loads(f["data"].attrs.get("cameras", "{}"))
        if camera not in cameras or "world_to_pixel" not in cameras[camera]:
            raise InputError(
                f"{path}: data.attrs['cameras'][{camera!r}].world_to_pixel: missing (train_generator.model.path "
                "projects the end effector with it; set it off for data without cameras)"
            )
        records[source] = cameras[camera]
    keyed = np.take_along_axis(ee, np.asarray(indices)[..., None], axis=1)  # (N, K, 3)
    points = np.empty(keyed.shape[:2] + (2,), np.float64)
    for i, source in enumerate(sources):
        record = records[source]
        camera_size = (round(2 * record["K"][1][2]), round(2 * record["K"][0][2]))  # (H, W), as the judge reads it
        points[i] = project(record["world_to_pixel"], keyed[i], camera_size, (height, width))
    points = 2 * points / np.array([width, height]) - 1  # pixels (u, v) from the top-left corner -> [-1, 1]
    return pad_for_patch_t(torch.from_numpy(points.astype(np.float32)), patch_size_t)


def train_generator(
    prepared_dir: str | Path,
    keyframes_dir: str | Path,
    vae_dir: str | Path,
    out_dir: str | Path,
    checkpoint_dir: str | Path,
    live_dir: str | Path,
    cfg: TrainGeneratorConfig,
    vae_cfg: VaeConfig,
    raw_root: str | Path = "data/raw",
) -> dict:
    """Fine-tune (full) or train (tiny) the CogVideoX I2V transformer on the key-frame clips of the training split
    (``raw_root``: the raw files the prepared ones came from, read for their cameras by ``model.path``)."""
    prepared, keyframes = Path(prepared_dir) / "train.h5", Path(keyframes_dir) / "train.h5"
    model = cfg.model
    clips = KeyframeClips(prepared, keyframes)
    if model.mirror_augment:
        clips = mirrored(clips, str(prepared), "train_generator.model.mirror_augment")
    instructions = clips.instructions
    frames, height, width = clips[0].shape[:3]
    # the frozen encoders run once, on this process's accelerator, then leave it to the transformer
    state = PartialState()
    vae = load_vae(vae_dir, vae_cfg)
    spatial, _, _ = latent_geometry(vae, height, width, model.patch_size)
    text = TextEncoder(model.text_encoder, model.max_text_tokens, model.pretrained, device=state.device)
    prompts = sorted(set(instructions))
    embeds, empty, text_dim = text.encode(prompts), text.encode([""])[0], text.dim
    del text  # (T5-XXL: ~9.5 GB in bf16)
    log.info(
        "train_generator: %d clips of %d key frames at %dx%d, %d distinct prompts",
        len(clips),
        frames,
        height,
        width,
        len(prompts),
    )
    seed_everything(cfg.loop.seed)  # model initialisation
    latent_frames = 0
    # the prior and the head's frame index cover whole latent clips: their length, padded as the cache pads it
    if model.text_prior or model.head_film or model.locator:
        with torch.no_grad():
            latent_frames = pad_for_patch_t(
                encode_video(vae, to_model(clips[0])[None].permute(0, 2, 1, 3, 4)), model.patch_size_t
            ).shape[1]
    transformer = build_transformer(
        model, vae.config.latent_channels, text_dim, height, width, frames, spatial, latent_frames
    )
    if model.text_standardise:
        transformer.set_text_statistics(embeds)
    if model.lora_rank:
        log.info(
            "train_generator: LoRA rank %d on %s: %d trainable parameters of %d",
            model.lora_rank,
            model.lora_targets,
            trainable_parameters(transformer),
            sum(p.numel() for p in transformer.parameters()),
        )
    data = [prepared, keyframes] + ([Path(vae_cfg.pretrained) / "vae"] if vae_cfg.pretrained else [Path(vae_dir)])
    if vae_cfg.pretrained:
        vae.enable_tiling()  # 17 frames at 768x1360 in one pass would not fit; diffusers' SFT scripts do the same
    vae.to(state.device)
    with state.main_process_first():  # rank 0 writes a disk cache, the others then find and reuse it
        cache = _latents(vae, clips, cfg, vae_cfg, data, checkpoint_dir)
    vae.to("cpu")
    targets = {}
    if model.locator:
        targets["plan_targets"] = plan_targets(prepared, clips.indices, model.patch_size_t)
    if model.path:
        targets["path_targets"] = path_targets(prepared, Path(raw_root), clips.indices, model.patch_size_t)
    dataset = CachedClips(cache, embeds, np.array([prompts.index(s) for s in instructions]), targets)
    pipeline = make_pipeline(
        vae, transformer, build_scheduler(model), image_conditioning=model.image_conditioning, residual=model.residual
    )
    loss = GeneratorLoss(pipeline, model, empty, height, width)
    result = train_and_save(
        "train_generator",
        transformer,
        loss,
        dataset,
        model,
        cfg.loop,
        data,
        out_dir,
        checkpoint_dir,
        live_dir,
        extra_meta={"keyframes": frames, "height": height, "width": width, "text_dim": text_dim},
        save=lambda folder, m: save_generator(folder, m, model),
        ema_decay=model.ema_decay,
    )
    return {"steps": result.steps, "final_loss": result.losses[-1]["loss"]}
