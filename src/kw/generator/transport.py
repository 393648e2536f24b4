"""A transport head: the generator's output latents may take the first frame's content from another place.

Why: with one sampling step from pure noise the generator returns a conditional mean, and where it is unsure where
a cube goes the cube fades where it stands and its colour smears onto the destination (docs/experiments.md). A cube
that moves is the first frame's content at a new place. :class:`TransportHead` lets every output latent (latent
frame ``t``, pixel ``x``) choose by attention a pixel ``y`` of the conditioning frame's latent ``c`` to copy, or a
"stay" slot (its own pixel), and returns the change that makes::

    delta_t(x) = sum_y a_t(x, y) c(y) - (1 - a_t(x, stay)) c(x)

which :class:`kw.generator.latent_head.KeyframeTransformer` adds to its estimate. The head moves content, it does not
make it: what it draws is as sharp as the first frame, and a cube it copies to the plate is taken from where the
first frame has it, in any arrangement.

Queries read the model's estimate at ``(t, x)`` beside the first frame at ``x``, their hidden layer scaled and
shifted (FiLM) by the pooled prompt and the latent frame's index (where the named cube should be now); keys read the
first frame at ``y``, scaled per channel by the prompt (so the named cube's keys can stand out). At the start the
query is zero (every other pixel alike) and the stay logit is ``log(h * w) + 4`` (``a_stay`` = 0.98): the head is
near the identity, ``delta`` near 0.

Conventions: latents ``(B, T', C, h, w)``; pixels flattened row-major (``x = row * w + column``); the conditioning
frame's latent ``c`` is ``(B, C, h, w)``, the prompt ``(B, D)`` (the mean token state).
"""

from __future__ import annotations

import math

import torch
from torch import nn

STAY_MARGIN = 4.0  # the stay logit's start above log(pixels): a_stay = 1 / (1 + exp(-4)) = 0.98 at initialisation


class TransportHead(nn.Module):
    """Copy attention from the output latents ``(B, T', C, h, w)`` to the conditioning latent ``(B, C, h, w)``,
    queries and keys ``width`` wide; ``frames``: the longest clip (latent frames) whose index it embeds."""

    def __init__(self, latent_channels: int, width: int, text_dim: int, frames: int):
        super().__init__()
        c = latent_channels
        self.width = width
        self.key_net = nn.Sequential(
            nn.Conv2d(c, width, 3, padding=1), nn.SiLU(), nn.Conv2d(width, width, 3, padding=1)
        )
        self.key_text = nn.Linear(text_dim, width)  # per-channel key scale 1 + this (zero at the start)
        self.query_in = nn.Conv2d(2 * c, width, 3, padding=1)
        self.query_text = nn.Linear(text_dim, 2 * width)  # FiLM of the query's hidden layer (zero at the start)
        self.query_frame = nn.Embedding(frames, 2 * width)
        self.query_out = nn.Conv2d(width, width + 1, 3, padding=1)  # the query, then the stay logit
        for layer in (self.key_text, self.query_text, self.query_out):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        nn.init.zeros_(self.query_frame.weight)

    def attention(self, estimate: torch.Tensor, first: torch.Tensor, prompt: torch.Tensor) -> tuple:
        """``(stay (B, T', h*w), moved (B, T', h*w, h*w))``: each output pixel's weight on staying and on each first-
        frame pixel (they sum to 1 over the stay slot and ``y``)."""
        b, t, c, h, w = estimate.shape
        if t > self.query_frame.num_embeddings:
            raise ValueError(
                f"transport head: a clip of {t} latent frames, embedded for {self.query_frame.num_embeddings}"
            )
        keys = self.key_net(first) * (1 + self.key_text(prompt))[:, :, None, None]  # (B, width, h, w)
        keys = keys.flatten(2)  # (B, width, h*w)
        inputs = torch.cat([estimate, first[:, None].expand(-1, t, -1, -1, -1)], dim=2).flatten(0, 1)
        film = (self.query_text(prompt)[:, None] + self.query_frame.weight[:t][None]).flatten(0, 1)  # (B*T', 2 width)
        scale, shift = film[:, : self.width, None, None], film[:, self.width :, None, None]
        hidden = nn.functional.silu(self.query_in(inputs) * (1 + scale) + shift)
        out = self.query_out(hidden).flatten(2)  # (B*T', width + 1, h*w)
        queries, stay = out[:, : self.width], out[:, self.width] + math.log(h * w) + STAY_MARGIN
        logits = torch.einsum("ndx,ndy->nxy", queries, keys.repeat_interleave(t, dim=0)) / math.sqrt(self.width)
        weights = torch.softmax(torch.cat([stay[..., None], logits], dim=-1), dim=-1)  # (B*T', h*w, 1 + h*w)
        return weights[..., 0].unflatten(0, (b, t)), weights[..., 1:].unflatten(0, (b, t))

    def forward(self, estimate: torch.Tensor, first: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        """``delta (B, T', C, h, w)``: the transported first frame minus the first frame (see the module's formula)."""
        b, t, c, h, w = estimate.shape
        stay, moved = self.attention(estimate, first, prompt)
        values = first.flatten(2).transpose(1, 2)  # (B, h*w, C)
        copied = torch.einsum("btxy,byc->btxc", moved, values)  # (B, T', h*w, C)
        delta = copied - (1 - stay)[..., None] * values[:, None]
        return delta.transpose(2, 3).reshape(b, t, c, h, w)
