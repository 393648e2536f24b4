"""A CogVideoX transformer with a convolutional output head at latent resolution (the tiny profile's generator).

Why: diffusers' ``CogVideoXTransformer3DModel`` ends in ``proj_out``, one linear map from each token's hidden state
(``heads x head_dim`` wide) to its ``patch_size**2 x patch_size_t x C`` latent numbers. When a token carries more
numbers than the width (tiny: 4 x 4 x 2 x 16 = 512 from 128), every output patch lies in a fixed rank-``width``
subspace: fine detail the subspace misses (the small cubes of the tiny dataset) cannot be generated at all. The
full profile's 3072-wide transformer has 2 x 2 x 2 x 16 = 128 numbers per token and no such cap, and keeps the
plain diffusers model.

:class:`KeyframeTransformer` keeps the diffusers transformer unchanged (its output is the coarse estimate) and adds
:class:`LatentHead`: a few 3x3 convolutions per latent frame over ``[coarse, transformer input]``, i.e. the coarse
estimate beside the noisy latents and the conditioning latents, at full latent resolution, whose output is added to the
coarse estimate. It is nonlinear and sees the conditioning frame's latent at every pixel, so what it outputs is not
confined to a subspace. Its last convolution starts at zero: at initialisation the model is the plain transformer
exactly. With ``head_film`` the head's hidden layers are scaled and shifted per latent frame by the pooled prompt plus a
learned embedding of the frame's index (FiLM, zero at the start), so the pathway at a cube's scale can tell which cube
the instruction names and when it should move. Three prompt options live here too: ``pooled_text`` (the mean token state
into the timestep embedding), ``text_standardise`` (token states standardised on the training prompts, the statistics
saved as buffers with the weights) and ``text_prior`` (a rank-r map from the mean token state to a whole latent clip,
added to the output and zero at the start: what the instruction alone predicts, such as a task's mean change from its
first frame, learned directly instead of through attention; the transformer learns what the first frame adds).
``transport`` adds :class:`kw.generator.transport.TransportHead` last: output latents that copy the first frame's
content from another place (a cube moved, not redrawn). ``locator`` adds :class:`kw.generator.locator.SceneLocator`
first: per-pixel maps of where the named objects stand in the first frame, beside the input at every latent frame;
``path`` adds, per latent frame, a bump where the end effector is planned to be (the true path while training).

The class is a diffusers ``ModelMixin`` with the transformer's config fields (the I2V pipeline reads
``patch_size``, ``patch_size_t``, ``in_channels``, ``sample_*``, ``ofs_embed_dim`` ... from ``config``), so
``save_pretrained`` / ``from_pretrained`` and ``CogVideoXImageToVideoPipeline`` take it as they take the original.
Conventions: latents ``(B, T', C, h, w)``, ``T'`` a multiple of ``patch_size_t``.
"""

from __future__ import annotations

import contextlib
from typing import Optional

import torch
from diffusers import CogVideoXTransformer3DModel
from diffusers.configuration_utils import ConfigMixin, register_to_config
from diffusers.models.modeling_outputs import Transformer2DModelOutput
from diffusers.models.modeling_utils import ModelMixin
from torch import nn

from kw.generator.locator import PATH_DIMS, PLAN_DIMS, SceneLocator, path_maps
from kw.generator.transport import TransportHead


class LatentHead(nn.Module):
    """``layers`` 3x3 convolutions (SiLU between), ``in_channels -> channels -> ... -> out_channels``, on
    ``(N, in_channels, h, w)``; the last one is zero-initialised (the head starts as the zero function). With
    ``condition_dim`` > 0 each hidden layer is scaled and shifted per sample by a linear map of ``condition (N,
    condition_dim)`` (FiLM), zero at the start."""

    def __init__(self, in_channels: int, channels: int, out_channels: int, layers: int, condition_dim: int = 0):
        super().__init__()
        self.channels, self.hidden_layers = channels, layers - 1
        self.film = nn.Linear(condition_dim, 2 * channels * (layers - 1)) if condition_dim else None
        if self.film is not None:
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)
        widths = [in_channels] + [channels] * (layers - 1) + [out_channels]
        convs = []
        for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
            convs.append(nn.Conv2d(a, b, 3, padding=1))
            if i < layers - 1:
                convs.append(nn.SiLU())
        nn.init.zeros_(convs[-1].weight)
        nn.init.zeros_(convs[-1].bias)
        self.net = nn.Sequential(*convs)

    def forward(self, x: torch.Tensor, condition: Optional[torch.Tensor] = None) -> torch.Tensor:
        if self.film is None:
            return self.net(x)
        # (N, hidden_layers, 2, channels, 1, 1): a scale and a shift per hidden layer and channel
        film = self.film(condition).view(len(x), self.hidden_layers, 2, self.channels, 1, 1)
        layers = list(self.net)
        for i in range(self.hidden_layers):
            x = layers[2 * i](x) * (1 + film[:, i, 0]) + film[:, i, 1]
            x = layers[2 * i + 1](x)
        return layers[-1](x)


def patchify(latents: torch.Tensor, p: int, p_t: int) -> torch.Tensor:
    """``(B, T', C, h, w)`` -> ``(B, N, C * p_t * p * p)`` in the order of CogVideoX 1.5's tokens (t, row, column)
    and of the numbers its ``proj_out`` emits per token (channel, frame, row, column): the inverse of its
    unpatchify."""
    b, t, c, h, w = latents.shape
    x = latents.reshape(b, t // p_t, p_t, c, h // p, p, w // p, p).permute(0, 1, 4, 6, 3, 2, 5, 7)
    return x.reshape(b, (t // p_t) * (h // p) * (w // p), c * p_t * p * p)


class TokenHead(nn.Module):
    """In place of diffusers' ``proj_out``: its linear map (kept) plus a two-layer MLP of each token's hidden state
    and its patch of the transformer's input (``context``, set per call by :class:`KeyframeTransformer`), whose
    last layer starts at zero. ``(B, N, width) -> (B, N, numbers)``."""

    def __init__(self, width: int, numbers: int, context: int, hidden: int):
        super().__init__()
        self.linear = nn.Linear(width, numbers)
        self.mlp = nn.Sequential(nn.Linear(width + context, hidden), nn.SiLU(), nn.Linear(hidden, numbers))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)
        self.context: Optional[torch.Tensor] = None

    def forward(self, hidden: torch.Tensor) -> torch.Tensor:
        return self.linear(hidden) + self.mlp(torch.cat([hidden, self.context.to(hidden.dtype)], dim=-1))


HEAD_KINDS = ("conv", "token")


class KeyframeTransformer(ModelMixin, ConfigMixin):
    """``CogVideoXTransformer3DModel`` (the fields it is built with) plus :class:`LatentHead` of ``head_channels``
    channels and ``head_layers`` convolutions; called exactly as the diffusers model is."""

    _supports_gradient_checkpointing = True

    @register_to_config
    def __init__(
        self,
        num_attention_heads: int = 4,
        attention_head_dim: int = 32,
        in_channels: int = 32,
        out_channels: int = 16,
        time_embed_dim: int = 64,
        ofs_embed_dim: Optional[int] = None,
        text_embed_dim: int = 384,
        num_layers: int = 4,
        dropout: float = 0.0,
        sample_width: int = 16,
        sample_height: int = 16,
        sample_frames: int = 17,
        patch_size: int = 4,
        patch_size_t: Optional[int] = 2,
        max_text_seq_length: int = 32,
        use_rotary_positional_embeddings: bool = True,
        use_learned_positional_embeddings: bool = False,
        head_kind: str = "conv",
        head_channels: int = 64,
        head_layers: int = 3,
        pooled_text: bool = False,
        text_standardise: bool = False,
        text_prior: int = 0,
        prior_frames: int = 0,
        head_film: bool = False,
        transport: int = 0,
        locator: int = 0,
        path: bool = False,
    ):
        super().__init__()
        if path and not locator:
            raise ValueError("path needs a locator (its plan says where the path goes)")
        extra = locator + int(path)  # input channels the locator adds: its maps, and the path's bump
        # the prompt statistics of the training set (set_text_statistics), saved with the weights
        self.register_buffer("text_mean", torch.zeros(max_text_seq_length, text_embed_dim))
        self.register_buffer("text_scale", torch.ones(text_embed_dim))
        # the locator's maps (and the path) join the input on channels (config.in_channels stays what the pipeline
        # passes)
        self.transformer = CogVideoXTransformer3DModel(
            num_attention_heads=num_attention_heads,
            attention_head_dim=attention_head_dim,
            in_channels=in_channels + extra,
            out_channels=out_channels,
            time_embed_dim=time_embed_dim,
            ofs_embed_dim=ofs_embed_dim,
            text_embed_dim=text_embed_dim,
            num_layers=num_layers,
            dropout=dropout,
            sample_width=sample_width,
            sample_height=sample_height,
            sample_frames=sample_frames,
            patch_size=patch_size,
            patch_size_t=patch_size_t,
            max_text_seq_length=max_text_seq_length,
            use_rotary_positional_embeddings=use_rotary_positional_embeddings,
            use_learned_positional_embeddings=use_learned_positional_embeddings,
        )
        if pooled_text:  # diffusers' TimestepEmbedding adds cond_proj(timestep_cond) to its input when it has one
            self.transformer.time_embedding.cond_proj = nn.Linear(
                text_embed_dim, num_attention_heads * attention_head_dim, bias=False
            )
            nn.init.zeros_(self.transformer.time_embedding.cond_proj.weight)
        self.token_head = head_kind == "token" and head_channels > 0
        if not head_channels:
            self.head = None
        elif head_kind == "token":
            per_token = patch_size * patch_size * (patch_size_t or 1)
            self.transformer.proj_out = TokenHead(
                num_attention_heads * attention_head_dim,
                per_token * out_channels,
                per_token * in_channels,
                head_channels,
            )
            self.head = None
        else:
            film = head_channels if head_film else 0
            self.head = LatentHead(in_channels + extra + out_channels, head_channels, out_channels, head_layers, film)
        if head_film:  # the head's FiLM input: the pooled prompt plus the latent frame's index, through a SiLU
            if head_kind != "conv" or not head_channels or prior_frames < 1:
                raise ValueError("head_film needs a conv head (head_channels > 0) and prior_frames (the clip length)")
            self.head_text = nn.Linear(text_embed_dim, head_channels)
            self.head_frame = nn.Embedding(prior_frames, head_channels)
        if transport:  # first-frame content moved by attention (kw.generator.transport)
            if prior_frames < 1:
                raise ValueError("transport needs prior_frames (the clip length)")
            self.transport_head = TransportHead(out_channels, transport, text_embed_dim, prior_frames)
        self.last_plan: Optional[torch.Tensor] = None  # (B, T', 3 or 5): the locator's plan of the last forward call
        self.given_path: Optional[torch.Tensor] = None  # (B, T', 2): the path to read instead of the plan's (training)
        if locator:  # per-pixel maps of the named objects (kw.generator.locator)
            if prior_frames < 1:
                raise ValueError("locator needs prior_frames (the clip length)")
            dims = PLAN_DIMS + PATH_DIMS * int(path)
            self.scene_locator = SceneLocator(out_channels, locator, text_embed_dim, prior_frames, plan_dims=dims)
        if text_prior:  # rank-r text-only prior: pooled prompt -> r weights -> r latent clips; zero at the start
            self.prior_text = nn.Linear(text_embed_dim, text_prior)
            self.prior_basis = nn.Parameter(
                torch.zeros(text_prior, prior_frames, out_channels, sample_height, sample_width)
            )

    @torch.no_grad()
    def set_text_statistics(self, prompt_embeds: torch.Tensor) -> None:
        """Standardise prompts on ``prompt_embeds (P, L, D)`` (the training set's distinct prompts): centred on
        their mean at each token position, scaled by their per-channel spread. Token states of prompts that differ
        in one word are otherwise nearly parallel (cosine 0.94 for a colour word, MiniLM): the shared part would
        dominate every gradient that reads them."""
        mean = prompt_embeds.mean(dim=0)
        self.text_mean.copy_(mean)
        self.text_scale.copy_((prompt_embeds - mean).flatten(0, 1).std(dim=0).clamp_min(1e-3))

    @contextlib.contextmanager
    def path_given(self, points: torch.Tensor):
        """Within the block, forward calls read the path ``points (B, T', 2)`` (the module's image-point
        convention: :mod:`kw.generator.locator`) instead of the plan's own: training shows the true path."""
        self.given_path = points
        try:
            yield
        finally:
            self.given_path = None

    def cache_context(self, name: str):
        """The pipeline wraps each denoising call in the transformer's cache context; it has none to keep here."""
        return contextlib.nullcontext()

    def forward(
        self,
        hidden_states: torch.Tensor,
        encoder_hidden_states: torch.Tensor,
        timestep,
        timestep_cond: Optional[torch.Tensor] = None,
        ofs=None,
        image_rotary_emb=None,
        attention_kwargs: Optional[dict] = None,
        return_dict: bool = True,
    ):
        """``hidden_states (B, T', 2C, h, w)`` (noisy latents, then conditioning latents, on channels) ->
        ``(B, T', C, h, w)``: the transformer's estimate plus the head's correction."""
        if self.token_head:  # the token head reads each token's patch of the input
            self.transformer.proj_out.context = patchify(
                hidden_states, self.config.patch_size, self.config.patch_size_t or 1
            )
        if self.config.text_standardise:
            encoder_hidden_states = (
                encoder_hidden_states - self.text_mean.to(encoder_hidden_states.dtype)
            ) / self.text_scale.to(encoder_hidden_states.dtype)
        if self.config.pooled_text:
            timestep_cond = encoder_hidden_states.mean(dim=1)
        if self.config.locator:  # the maps at every latent frame, after the conditioning channels
            pooled = encoder_hidden_states.mean(dim=1).to(hidden_states.dtype)
            first = hidden_states[:, 0, self.config.out_channels :]
            probabilities = self.scene_locator.probabilities(first, pooled)
            # kept for the plan loss (kw.generator.model.GeneratorLoss), which reads it after this call
            self.last_plan = self.scene_locator.plan(probabilities, pooled, hidden_states.shape[1])
            maps = self.scene_locator.peaked(probabilities)
            hidden_states = torch.cat([hidden_states, maps[:, None].expand(-1, hidden_states.shape[1], -1, -1, -1)], 2)
            if self.config.path:  # at each latent frame, a bump where the end effector is (given) or planned to be
                points = self.last_plan[..., PLAN_DIMS:].detach()
                if self.given_path is not None:  # classifier-free guidance stacks copies of the batch: one path each
                    points = self.given_path.to(points.device).repeat(len(points) // len(self.given_path), 1, 1)
                bumps = path_maps(points.to(hidden_states.dtype), *hidden_states.shape[-2:])
                hidden_states = torch.cat([hidden_states, bumps], dim=2)
        coarse = self.transformer(
            hidden_states=hidden_states,
            encoder_hidden_states=encoder_hidden_states,
            timestep=timestep,
            timestep_cond=timestep_cond,
            ofs=ofs,
            image_rotary_emb=image_rotary_emb,
            attention_kwargs=attention_kwargs,
            return_dict=False,
        )[0]
        if self.token_head:
            self.transformer.proj_out.context = None
        out = coarse
        if self.head is not None and not self.token_head:
            b, t = coarse.shape[:2]
            features = torch.cat([coarse, hidden_states.to(coarse.dtype)], dim=2).flatten(0, 1)
            condition = None
            if self.config.head_film:  # (B * T', head_channels): which cube the prompt names, and when
                pooled = self.head_text(encoder_hidden_states.mean(dim=1).to(coarse.dtype))  # (B, channels)
                frame = self.head_frame.weight[:t].to(coarse.dtype)  # (T', channels)
                condition = torch.nn.functional.silu(pooled[:, None] + frame[None]).flatten(0, 1)
            out = coarse + self.head(features, condition).unflatten(0, (b, t))
        if self.config.text_prior:
            weights = self.prior_text(encoder_hidden_states.mean(dim=1).to(out.dtype))  # (B, r)
            out = out + torch.einsum("br,rtchw->btchw", weights, self.prior_basis.to(out.dtype))
        if self.config.transport:  # the conditioning frame's latent follows the noisy latents on channels
            first = hidden_states[:, 0, out.shape[2] : 2 * out.shape[2]].to(out.dtype)
            out = out + self.transport_head(out, first, encoder_hidden_states.mean(dim=1).to(out.dtype))
        return Transformer2DModelOutput(sample=out) if return_dict else (out,)


def transformer_class(config: dict):
    """The class a saved transformer folder's ``config.json`` (``_class_name``) names: ours or diffusers'."""
    return (
        KeyframeTransformer
        if config.get("_class_name") == KeyframeTransformer.__name__
        else CogVideoXTransformer3DModel
    )
