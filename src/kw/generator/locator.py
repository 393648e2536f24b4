"""A scene locator: maps of where the named objects stand in the first frame, read per pixel, beside the generator's
input.

Why: the generator has to find the named cube and its destination in a new arrangement, and a transformer with
positional tokens finds it easier to remember where a cube stood in each training demo than to read it (so does a
small CNN given pixel coordinates: docs/experiments.md). What tells the named cube is its colour, a property of each
pixel. :class:`SceneLocator` reads the conditioning frame's latent with 1x1 convolutions only, scaled and shifted
(FiLM) by the pooled prompt, and softmaxes ``maps`` logits over the pixels: a map can say "the pixels of the named
colour", never "where this training demo had it". Its maps (each divided by its peak, so 1 where it points) join
the transformer's input and the conv head's features at every latent frame
(:class:`kw.generator.latent_head.KeyframeTransformer`).

What trains the maps: the diffusion loss through them, plus (``locator_weight`` > 0) a plan loss: each map's
soft-argmax ``(u, v)`` and the prompt predict, linearly, the end effector's position at every key frame
(:meth:`SceneLocator.plan`), against the recorded ``ee_pos`` every LIBERO demo carries. A linear read-out of a few
points cannot remember arrangements, so the loss is lowest when the points sit on what the path depends on: the
named cube and its destination.

A path (``path`` in :class:`~kw.generator.latent_head.KeyframeTransformer`): the plan also says where the end
effector appears in the image at each key frame, and the generator reads, at each latent frame, a bump at that
point (:func:`path_maps`): the arm's place per frame is then an input, not something the one-step estimate has to
average over. Training gives the true points (jittered); sampling gives the plan's own.

Conventions: the conditioning latent ``(B, C, h, w)``, the prompt ``(B, D)`` (the mean token state); pixel
coordinates ``(u, v)`` in ``[-1, 1]``, ``u`` along the width, ``v`` down the rows (row 0 at the top); the plan
``(B, T', 3)`` per latent frame, in the units its targets were standardised to (``(B, T', 5)`` with a path: then
the image point ``(u, v)`` of the end effector follows, in ``[-1, 1]`` from the image's left/top edge to its
right/bottom edge, pixel ``j`` of ``w`` centred at ``(2j + 1) / w - 1``).
"""

from __future__ import annotations

import torch
from torch import nn

PLAN_DIMS = 3  # the plan's numbers per latent frame: the end effector's (x, y, z)
PATH_DIMS = 2  # and with a path, its image point (u, v)
PATH_SIGMA = 1.0  # the path bump's standard deviation, in latent pixels (a cube is about one)


def path_maps(points: torch.Tensor, height: int, width: int, sigma: float = PATH_SIGMA) -> torch.Tensor:
    """``points (B, T', 2)`` image points (the module's convention) -> ``(B, T', 1, height, width)`` Gaussian bumps
    of ``sigma`` latent pixels, 1 at each point; a point off the image gives a map that fades towards it."""
    v = (torch.arange(height, device=points.device, dtype=points.dtype) * 2 + 1) / height - 1  # (h,) row centres
    u = (torch.arange(width, device=points.device, dtype=points.dtype) * 2 + 1) / width - 1
    du = (u[None, None, :] - points[..., :1]) * (width / 2)  # (B, T', w) in latent pixels
    dv = (v[None, None, :] - points[..., 1:]) * (height / 2)  # (B, T', h)
    bump = torch.exp(-(dv[..., :, None] ** 2 + du[..., None, :] ** 2) / (2 * sigma**2))
    return bump[:, :, None]


class SceneLocator(nn.Module):
    """``maps`` per-pixel maps of ``latent_channels``-channel latents, ``hidden`` wide; the plan covers ``frames``
    latent frames, of ``plan_dims`` numbers each (:data:`PLAN_DIMS`, plus :data:`PATH_DIMS` with a path)."""

    def __init__(
        self, latent_channels: int, maps: int, text_dim: int, frames: int, hidden: int = 64, plan_dims: int = PLAN_DIMS
    ):
        super().__init__()
        self.frames, self.plan_dims = frames, plan_dims
        self.inp = nn.Conv2d(latent_channels, hidden, 1)
        self.mid = nn.Conv2d(hidden, hidden, 1)
        self.out = nn.Conv2d(hidden, maps, 1)
        self.film = nn.Linear(text_dim, 4 * hidden)  # a scale and a shift for each hidden layer (zero at the start)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.plan_points = nn.Linear(2 * maps, frames * plan_dims)
        self.plan_text = nn.Linear(text_dim, frames * plan_dims)

    def probabilities(self, first: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        """``(B, maps, h, w)``: each map a distribution over the first frame's pixels (sums to 1)."""
        b, _, h, w = first.shape
        g1, b1, g2, b2 = self.film(prompt)[:, :, None, None].chunk(4, dim=1)
        x = nn.functional.silu(self.inp(first) * (1 + g1) + b1)
        x = nn.functional.silu(self.mid(x) * (1 + g2) + b2)
        return torch.softmax(self.out(x).flatten(2), dim=-1).view(b, -1, h, w)

    @staticmethod
    def points(probabilities: torch.Tensor) -> torch.Tensor:
        """``(B, maps, 2)``: each map's expected ``(u, v)`` in ``[-1, 1]`` (the soft-argmax)."""
        h, w = probabilities.shape[-2:]
        v = torch.linspace(-1, 1, h, device=probabilities.device, dtype=probabilities.dtype)
        u = torch.linspace(-1, 1, w, device=probabilities.device, dtype=probabilities.dtype)
        return torch.stack([(probabilities.sum(2) * u).sum(-1), (probabilities.sum(3) * v).sum(-1)], dim=-1)

    def plan(self, probabilities: torch.Tensor, prompt: torch.Tensor, frames: int) -> torch.Tensor:
        """``(B, frames, plan_dims)``: the end effector at each latent frame, linear in the maps' points and the
        prompt."""
        if frames > self.frames:
            raise ValueError(f"scene locator: a clip of {frames} latent frames, a plan of {self.frames}")
        flat = self.plan_points(self.points(probabilities).flatten(1)) + self.plan_text(prompt)
        return flat.view(len(flat), self.frames, self.plan_dims)[:, :frames]

    @staticmethod
    def peaked(probabilities: torch.Tensor) -> torch.Tensor:
        """``(B, maps, h, w)``: each map divided by its peak (1 where it points), what the generator reads."""
        return probabilities / probabilities.amax(dim=(2, 3), keepdim=True)

    def forward(self, first: torch.Tensor, prompt: torch.Tensor) -> torch.Tensor:
        """``(B, maps, h, w)``: the maps the generator reads (:meth:`peaked` of :meth:`probabilities`)."""
        return self.peaked(self.probabilities(first, prompt))
