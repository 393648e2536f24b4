"""Key-frame generator (paper section 3.3): CogVideoX image-to-video fine-tuned on key-frame clips.

The K key frames of a training episode form one short video; its first frame is the conditioning image and its
instruction the prompt. Training follows diffusers' CogVideoX I2V SFT recipe:
- only the transformer trains; the VAE and the text encoder are frozen, and their outputs are cached once
  (:func:`encode_clip_batches`; in memory or on disk, see ``kw.generator.latent_cache``): the clip's latent
  posterior (mean, std: a fresh latent is sampled every step), the conditioning latents and the prompt's token
  states;
- the conditioning frame gets a little pixel noise (``sigma = exp(N(image_noise_mean, image_noise_std))``) before it
  is VAE-encoded (a posterior sample, as the pipeline draws at inference), then it is zero-padded in time to the
  clip's latent length (or repeated at every latent frame: ``image_conditioning``, :func:`conditioning_latents`)
  and concatenated on channels with the noisy latents (so the transformer's ``in_channels`` is twice the VAE's
  latent channels);
- ``condition_noise`` > 0 adds a fresh Gaussian draw to the cached conditioning latents at every step
  (:func:`noisy_condition`; a regulariser of ours, off by default), so a clip is not told apart by its first frame;
- ``image_dropout`` > 0 zeroes the conditioning channels of that share of clips, so the model also learns what
  the instruction alone predicts; sampling can then guide between the two (:class:`ImageGuided`);
- with ``residual`` the target is each latent frame minus the (repeated) image latent, and the pipeline adds the
  image latent back before decoding;
- v-prediction: the output is turned into an x0 estimate with ``scheduler.get_velocity(out, noisy, t)`` and
  compared with the clean latents, weighted by ``1 / (1 - alphas_cumprod[t])`` (the v-loss; or, with
  ``prediction_type`` ``sample``, the output is the x0 estimate; ``loss_weighting`` ``x0`` weighs every noise
  level alike);
- with ``patch_size_t = 2`` (CogVideoX 1.5) an odd latent length is made even by repeating the first latent frame
  at the front, which is what ``CogVideoXImageToVideoPipeline`` discards after sampling; ``ofs = 2`` as it passes;
- a share ``text_dropout`` of prompts is replaced by the empty prompt so classifier-free guidance works.

Rotary embeddings come from the pipeline's own ``_prepare_rotary_positional_embeddings``, so training and
inference position tokens identically. Conventions: latents ``(B, T', C, h, w)``; clips of ``K = 1 + 8n`` frames.
"""

from __future__ import annotations

import contextlib

from pathlib import Path
from typing import Dict, Iterator, Mapping, Optional, Sequence

import numpy as np
import torch
from tqdm import tqdm

from kw.errors import InputError
from kw.generator.config import GeneratorConfig
from kw.generator.vae import scale_image_latents, spatial_factor
from kw.weights import load_pretrained

OFS = 2.0  # the offset-embedding value CogVideoXImageToVideoPipeline passes for CogVideoX1.5-I2V


def build_transformer(
    cfg: GeneratorConfig,
    latent_channels: int,
    text_dim: int,
    height: int,
    width: int,
    num_frames: int,
    spatial: int,
    latent_frames: int = 0,
):
    """The generator's transformer: the checkpoint's (``cfg.pretrained``), or a new one, ours
    (:class:`kw.generator.latent_head.KeyframeTransformer`) when a head or prompt option asks for it.
    ``latent_frames``: the clips' latent length after padding (needed by ``cfg.text_prior`` and ``cfg.head_film``)."""
    from diffusers import CogVideoXTransformer3DModel

    if cfg.pretrained:
        model = load_pretrained(
            CogVideoXTransformer3DModel, "train_generator.model.pretrained", cfg.pretrained, "transformer"
        )
    else:
        from kw.generator.latent_head import KeyframeTransformer

        ours = bool(
            cfg.head_channels
            or cfg.pooled_text
            or cfg.text_standardise
            or cfg.text_prior
            or cfg.transport
            or cfg.locator
        )
        head = (
            {
                "head_kind": cfg.head_kind,
                "head_channels": cfg.head_channels,
                "head_layers": cfg.head_layers,
                "pooled_text": cfg.pooled_text,
                "text_standardise": cfg.text_standardise,
                "head_film": cfg.head_film,
            }
            if ours
            else {}
        )
        if cfg.text_prior or cfg.head_film or cfg.transport or cfg.locator:
            if latent_frames < 1:
                raise ValueError(
                    "train_generator.model.text_prior, head_film, transport and locator need the clips' latent length"
                )
            head.update(
                text_prior=cfg.text_prior, prior_frames=latent_frames, transport=cfg.transport, locator=cfg.locator
            )
            if cfg.path:  # only when on: a saved config without it loads as before
                head.update(path=True)
        model = (KeyframeTransformer if ours else CogVideoXTransformer3DModel)(
            num_attention_heads=cfg.num_attention_heads,
            attention_head_dim=cfg.attention_head_dim,
            in_channels=2 * latent_channels,
            out_channels=latent_channels,
            time_embed_dim=cfg.time_embed_dim,
            ofs_embed_dim=cfg.time_embed_dim if cfg.ofs_embedding else None,
            text_embed_dim=text_dim,
            num_layers=cfg.num_layers,
            dropout=cfg.dropout,
            sample_width=width // spatial,
            sample_height=height // spatial,
            sample_frames=num_frames,
            patch_size=cfg.patch_size,
            patch_size_t=cfg.patch_size_t or None,
            max_text_seq_length=cfg.max_text_tokens,
            use_rotary_positional_embeddings=True,
            use_learned_positional_embeddings=False,
            **head,
        )
    if cfg.lora_rank:
        from kw.generator.lora import add_lora

        add_lora(model, cfg)
    if cfg.gradient_checkpointing:
        model.enable_gradient_checkpointing()
    return model


def build_scheduler(cfg: GeneratorConfig):
    """CogVideoX's DPM scheduler: from the checkpoint (full) or CogVideoX-5B's settings (zero SNR) with
    ``cfg.prediction_type``."""
    from diffusers import CogVideoXDPMScheduler

    if cfg.pretrained:
        folder = Path(cfg.pretrained) / "scheduler"
        if not (folder / "scheduler_config.json").is_file():
            raise InputError(
                f"train_generator.model.pretrained={cfg.pretrained!r}: {folder}/scheduler_config.json not found"
            )
        return CogVideoXDPMScheduler.from_pretrained(folder, local_files_only=True)
    return CogVideoXDPMScheduler(
        num_train_timesteps=1000,
        beta_start=0.00085,
        beta_end=0.012,
        beta_schedule="scaled_linear",
        prediction_type=cfg.prediction_type,
        clip_sample=False,
        set_alpha_to_one=True,
        rescale_betas_zero_snr=True,
        snr_shift_scale=1.0,
        timestep_spacing="trailing",
    )


def conditioning_latents(image: torch.Tensor, latent_frames: int, mode: str, patch_size_t: int = 0) -> torch.Tensor:
    """The conditioning channels of a clip of ``latent_frames`` latent frames (before :func:`pad_for_patch_t`),
    from the image latent ``(B, 1, C, h, w)``, as ``CogVideoXImageToVideoPipeline`` feeds them when sampling:
    ``first``: the image latent, then zeros up to the padded length; ``repeat``: the image latent at every frame."""
    frames = latent_frames + ((-latent_frames) % patch_size_t if patch_size_t else 0)
    if mode == "repeat":
        return image.expand(-1, frames, *image.shape[2:]).clone()
    padded = image.new_zeros(image.shape[0], frames, *image.shape[2:])
    padded[:, :1] = image
    return padded


def make_pipeline(vae, transformer, scheduler, text=None, image_conditioning: str = "first", residual: bool = False):
    """The diffusers I2V pipeline over our modules (``text``: a :class:`kw.generator.text.TextEncoder` or None when
    prompts are passed as embeddings); ``image_conditioning`` as :func:`conditioning_latents`; with ``residual``
    the sampled latents are differences from the image latent, which is added back before decoding."""
    from diffusers import CogVideoXImageToVideoPipeline

    class KeyframePipeline(CogVideoXImageToVideoPipeline):
        """CogVideoX I2V with the conditioning layout (and target) the transformer was trained with."""

        def prepare_latents(self, *args, **kwargs):
            latents, image_latents = super().prepare_latents(*args, **kwargs)
            # the pipeline's first latent frame is the image's in both layouts
            self.image_latent = image_latents[:, :1]
            image_latents = image_latents[:, :1].expand_as(image_latents).clone()
            return latents, image_latents

        def decode_latents(self, latents):  # (B, T', C, h, w), after the patch_size_t padding is dropped
            return super().decode_latents(latents + self.image_latent if residual else latents)

    if image_conditioning == "first":
        return CogVideoXImageToVideoPipeline(
            tokenizer=getattr(text, "tokenizer", None),
            text_encoder=getattr(text, "model", None),
            vae=vae,
            transformer=transformer,
            scheduler=scheduler,
        )
    return KeyframePipeline(
        tokenizer=getattr(text, "tokenizer", None),
        text_encoder=getattr(text, "model", None),
        vae=vae,
        transformer=transformer,
        scheduler=scheduler,
    )


class ImageGuided(torch.nn.Module):
    """Guidance on the conditioning frame, as InstructPix2Pix guides on its input image: the transformer is called
    with and without its conditioning channels (the second half of ``hidden_states``' channels, zeroed as
    ``image_dropout`` trained it) and returns ``free + scale * (conditioned - free)``. ``scale`` 1 is the
    conditioned model; below 1 it leans on what the instruction alone predicts. Anything else (``config``,
    ``dtype``, ``cache_context``, which the pipeline reads) is the transformer's; one call runs the two branches as
    one batch."""

    def __init__(self, transformer: torch.nn.Module, scale: float):
        super().__init__()
        self.transformer, self.scale = transformer, scale

    def __getattr__(self, name: str):
        try:
            return super().__getattr__(name)  # parameters, submodules (the transformer itself)
        except AttributeError:
            if name == "transformer":  # not set yet (a copy being built): no recursion
                raise
            return getattr(self.transformer, name)

    def forward(
        self,
        hidden_states: torch.Tensor,
        encoder_hidden_states: torch.Tensor,
        timestep: torch.Tensor,
        ofs: Optional[torch.Tensor] = None,
        **kwargs,
    ):
        channels = hidden_states.shape[2] // 2
        free = torch.cat([hidden_states[:, :, :channels], torch.zeros_like(hidden_states[:, :, channels:])], 2)

        def twice(x: Optional[torch.Tensor]) -> Optional[torch.Tensor]:
            return None if x is None else torch.cat([x, x])

        kwargs.pop("return_dict", None)
        out = self.transformer(
            hidden_states=torch.cat([hidden_states, free]),
            encoder_hidden_states=twice(encoder_hidden_states),
            timestep=twice(timestep),
            ofs=twice(ofs),
            return_dict=False,
            **kwargs,
        )[0]
        conditioned, unconditioned = out.chunk(2)
        return (unconditioned + self.scale * (conditioned - unconditioned),)


def image_guided(transformer: torch.nn.Module, scale: float, image_dropout: float, where: str) -> torch.nn.Module:
    """``transformer`` under :class:`ImageGuided` at ``scale`` (itself at 1), or an :class:`InputError` when the
    generator in ``where`` was trained with ``image_dropout`` 0 and so predicts nothing without its first frame."""
    if scale == 1:
        return transformer
    if not image_dropout:
        raise InputError(
            f"rollout.image_guidance={scale}: the generator in {where} was trained with image_dropout 0, "
            "so it predicts nothing without its first frame; set rollout.image_guidance=1 or train "
            "with train_generator.model.image_dropout > 0"
        )
    return ImageGuided(transformer, scale)


def pad_for_patch_t(latents: torch.Tensor, patch_size_t: int) -> torch.Tensor:
    """``(B, T', ...)``: repeat the first latent frame in front until T' is a multiple of ``patch_size_t``."""
    extra = (-latents.shape[1]) % patch_size_t if patch_size_t else 0
    return torch.cat([latents[:, :1].expand(-1, extra, *latents.shape[2:]), latents], dim=1) if extra else latents


@torch.no_grad()
def encode_clip_batches(
    vae, clips: Sequence[np.ndarray], cfg: GeneratorConfig, seed: int, batch: int = 4, patch_size_t: int = 0
) -> Iterator[Dict[str, torch.Tensor]]:
    """Encode key-frame clips ``clips[i]: (K, H, W, 3) uint8`` (any indexable sequence: read as they are needed),
    ``batch`` at a time. Yields per batch ``latent_mean``/``latent_std`` ``(B, T', C, h, w)`` (scaled) and padded
    conditioning latents ``image_latents`` of the same shape. The conditioning noise is drawn from ``seed`` and
    the clip's index, so the result does not depend on ``batch``'s grouping."""
    from kw.visual.tensors import to_model

    s, device = vae.config.scaling_factor, next(vae.parameters()).device
    for start in tqdm(range(0, len(clips), batch), desc="cache latents", unit="batch", mininterval=5):
        rows = range(start, min(start + batch, len(clips)))
        chunk = torch.stack([to_model(clips[i]) for i in rows]).permute(0, 2, 1, 3, 4)  # B,3,K,H,W (CPU)
        dist = vae.encode(chunk.to(device)).latent_dist
        mean = pad_for_patch_t((dist.mean * s).permute(0, 2, 1, 3, 4), patch_size_t)
        std = pad_for_patch_t((dist.std * s).permute(0, 2, 1, 3, 4), patch_size_t)
        noisy_first, draws = [], []
        for j in range(len(chunk)):
            g = torch.Generator().manual_seed(int(np.random.default_rng([seed, start + j]).integers(2**62)))
            sigma = float(torch.exp(cfg.image_noise_mean + cfg.image_noise_std * torch.randn((), generator=g)))
            noisy_first.append(chunk[j, :, :1] + sigma * torch.randn(chunk[j, :, :1].shape, generator=g))
            draws.append(g)
        first_dist = vae.encode(torch.stack(noisy_first).to(device)).latent_dist
        # a posterior sample, as the I2V pipeline's prepare_latents takes at inference (and diffusers' SFT script)
        eps = torch.stack([torch.randn(first_dist.mean.shape[1:], generator=g) for g in draws]).to(device)
        first = first_dist.mean + first_dist.std * eps
        image = scale_image_latents(vae, first).permute(0, 2, 1, 3, 4)  # (B, 1, C, h, w)
        padded = conditioning_latents(image, dist.mean.shape[2], cfg.image_conditioning, patch_size_t)
        yield {"latent_mean": mean.cpu(), "latent_std": std.cpu(), "image_latents": padded.cpu()}


def cache_clips(
    vae, clips: Sequence[np.ndarray], cfg: GeneratorConfig, seed: int, batch: int = 4, patch_size_t: int = 0
) -> Dict[str, torch.Tensor]:
    """:func:`encode_clip_batches`, kept in memory: each field ``(N, T', C, h, w)``."""
    parts = list(encode_clip_batches(vae, clips, cfg, seed, batch, patch_size_t))
    return {name: torch.cat([p[name] for p in parts]) for name in parts[0]}


class CachedClips(torch.utils.data.Dataset):
    """Cached latents plus the token states of each clip's prompt, and its per-clip targets if given (``targets``
    ``{name: (N, ...)}``, e.g. ``plan_targets (N, T', 3)``, the standardised end-effector position at each latent
    frame, and ``path_targets (N, T', 2)``, its image point: :mod:`kw.generator.train`)."""

    def __init__(
        self,
        cache: Mapping[str, Sequence[torch.Tensor]],
        prompt_embeds: torch.Tensor,
        prompt_index: np.ndarray,
        targets: Optional[Mapping[str, torch.Tensor]] = None,
    ):
        self.cache, self.prompts, self.index = cache, prompt_embeds, np.asarray(prompt_index)
        self.targets = dict(targets or {})

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> Dict[str, torch.Tensor]:
        item = {k: v[i] for k, v in self.cache.items()}  # in-memory tensors or a kw.generator.latent_cache.LatentFile
        item["prompt_embeds"] = self.prompts[self.index[i]]
        item.update({name: values[i] for name, values in self.targets.items()})
        return item


class GeneratorLoss:
    """The I2V SFT objective on cached clips; ``loss_fn(transformer, batch)`` for ``kw.training.loop.fit``."""

    def __init__(self, pipeline, cfg: GeneratorConfig, empty_prompt: torch.Tensor, height: int, width: int):
        self.pipeline, self.cfg, self.empty = pipeline, cfg, empty_prompt
        self.height, self.width = height, width
        self._rotary: Dict[tuple, tuple] = {}

    def rotary(self, latent_frames: int, device) -> tuple:
        key = (latent_frames, str(device))
        if key not in self._rotary:
            self._rotary[key] = self.pipeline._prepare_rotary_positional_embeddings(
                self.height, self.width, latent_frames, device
            )
        return self._rotary[key]

    def __call__(self, transformer, batch: Dict[str, torch.Tensor]) -> torch.Tensor:
        scheduler = self.pipeline.scheduler
        # a posterior sample of each clip: (B, T', C, h, w), T' latent frames (padded to patch_size_t)
        latents = batch["latent_mean"] + batch["latent_std"] * torch.randn_like(batch["latent_std"])
        where = change_weights(batch["latent_mean"], batch["image_latents"][:, :1], self.cfg.change_weight)
        if self.cfg.residual:
            latents = latents - batch["image_latents"]
        b, device = latents.shape[0], latents.device
        prompts = batch["prompt_embeds"]  # (B, L, D) text-encoder states
        drop = torch.rand(b, device=device) < self.cfg.text_dropout
        prompts = torch.where(drop[:, None, None], self.empty.to(device, prompts.dtype), prompts)
        lo, hi = self.cfg.train_timesteps  # within CogVideoX's 1000 training steps (GeneratorConfig checks it)
        t = torch.randint(lo, hi, (b,), device=device).long()  # (B,) one noise level per clip
        if self.cfg.pure_noise_share:
            top = scheduler.config.num_train_timesteps - 1
            t = torch.where(torch.rand(b, device=device) < self.cfg.pure_noise_share, top, t)
        noise = torch.randn_like(latents)
        noisy = scheduler.add_noise(latents, noise, t)
        condition = noisy_condition(batch["image_latents"], self.cfg.condition_noise)
        if self.cfg.image_dropout:
            kept = torch.rand(b, device=device) >= self.cfg.image_dropout
            condition = condition * kept[:, None, None, None, None].to(condition.dtype)
        inputs = torch.cat([noisy, condition], dim=2)  # (B, T', 2C, h, w): CogVideoX I2V's channel concat
        config = getattr(transformer, "module", transformer).config
        ofs = latents.new_full((b,), OFS) if config.ofs_embed_dim else None
        module = getattr(transformer, "module", transformer)
        given = contextlib.nullcontext()
        if self.cfg.path:  # the true path (kw.generator.locator), jittered as far as a plan may miss it
            path = batch["path_targets"].to(device)
            given = module.path_given(path + self.cfg.path_jitter * torch.randn_like(path))
        with given:  # (B, T', C, h, w): the x0 or v estimate of the clip's latents
            out = transformer(
                hidden_states=inputs,
                encoder_hidden_states=prompts,
                timestep=t,
                ofs=ofs,
                image_rotary_emb=self.rotary(latents.shape[1], device),
                return_dict=False,
            )[0]
        # v-prediction -> x0 estimate (get_velocity is its own inverse in this form); x0-prediction is x0
        x0 = out if scheduler.config.prediction_type == "sample" else scheduler.get_velocity(out, noisy, t)
        if self.cfg.loss_weighting == "v":
            weights = (1 / (1 - scheduler.alphas_cumprod.to(device)[t])).view(b, 1, 1, 1, 1)  # the v loss, on x0
        else:
            weights = latents.new_ones(b, 1, 1, 1, 1)
        loss = (weights * where * (x0.float() - latents.float()) ** 2).mean()
        if self.cfg.locator and self.cfg.locator_weight:
            # the scene locator's plan of this call (kw.generator.locator): the key frames' end effector
            targets = batch["plan_targets"]
            if self.cfg.path:  # and where it appears in the image
                targets = torch.cat([targets, batch["path_targets"]], dim=-1)
            plan = module.last_plan
            loss = loss + self.cfg.locator_weight * ((plan.float() - targets.float().to(plan.device)) ** 2).mean()
        return loss


def noisy_condition(image_latents: torch.Tensor, std: float) -> torch.Tensor:
    """Conditioning latents ``(B, T', C, h, w)`` with one fresh Gaussian draw of ``std`` per clip added to its
    frame's latent wherever that latent is present (every frame when repeated, the first when zero-padded): the
    cached conditioning is otherwise the same at every epoch, which lets a small model tell each training clip by
    its first frame. ``std`` 0 returns the input."""
    if not std:
        return image_latents
    present = image_latents.flatten(2).abs().amax(dim=2) > 0  # (B, T'): not a padding frame
    draw = std * torch.randn_like(image_latents[:, :1])
    return image_latents + draw * present[:, :, None, None, None].to(image_latents.dtype)


def change_weights(latents: torch.Tensor, first: torch.Tensor, strength: float) -> torch.Tensor:
    """Per-latent loss weights ``(B, F, 1, h, w)`` of clips ``latents (B, F, C, h, w)`` against their first frame's
    latent ``first (B, 1, C, h, w)``: ``1 + strength * d / mean(d)``, ``d`` the channel-mean absolute change, its mean
    over the clip. ``strength`` 0 gives ones (a tensor of shape ``(1, 1, 1, 1, 1)``)."""
    if not strength:
        return latents.new_ones(1, 1, 1, 1, 1)
    distance = (latents.float() - first.float()).abs().mean(dim=2, keepdim=True)
    scale = distance.mean(dim=(1, 2, 3, 4), keepdim=True).clamp_min(1e-8)
    return 1 + strength * distance / scale


def latent_geometry(vae, height: int, width: int, patch_size: int = 2) -> tuple:
    """Spatial factor and latent (h, w) for frames of ``height`` x ``width``."""
    f = spatial_factor(vae)
    if height % (patch_size * f) or width % (patch_size * f):
        raise ValueError(
            f"frames {height}x{width}: must be divisible by {patch_size * f} (VAE factor {f} x patch {patch_size})"
        )
    return f, height // f, width // f
