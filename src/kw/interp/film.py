"""FILM frame interpolator (Reda et al., ECCV 2022) in PyTorch: paper section 3.4's "light interpolator".

Architecture, as in FILM's ``interpolator.py``:
1. **Image pyramids** of both inputs (``pyramid_levels`` levels, 2x average pooling).
2. **Shared-weight feature extractor**: one sub-tree CNN runs on every pyramid level and yields ``sub_levels``
   features at successively halved scales; features of the same resolution coming from different pyramid levels are
   concatenated ("cascaded"), so coarse levels see the same weights as fine ones (scale-agnostic motion).
3. **Bidirectional residual flow pyramid**: from the coarsest level up, the flow is upsampled (x2 in size and
   magnitude), the other image's features are warped with it and a small CNN predicts the residual. The finest
   ``specialized_levels`` levels have their own flow CNNs; coarser levels share one.
4. **Warping to time t**: the flows (in pixels) are scaled by ``t`` and ``1 - t`` and the image + feature pyramids
   of both inputs are backward-warped to time t (bilinear ``grid_sample``).
5. **Fusion decoder**: a U-Net-style decoder over the ``fusion_pyramid_levels`` finest levels of the warped images,
   features and flows predicts the output frame.

The model is time-conditioned (``t`` in (0, 1) per sample). Steps 1-2 depend only on each input image and step 3
only on each pair, so inference splits the forward pass in three (:meth:`FILM.encode`, :meth:`FILM.pair_flows`,
:meth:`FILM.synthesize`): a sequence of K key frames with many in-between times costs K encodings, K - 1 flow
pyramids and one warp + fusion per in-between frame (:func:`interpolate_pairs`), where calling ``forward`` per
frame would recompute features and flows for every frame. ``forward`` (training: one ``t`` per sample) is the
composition of the three and gives the same numbers.
Conventions: images ``(B, 3, H, W) float32`` in [-1, 1] at the interface (inside, [0, 1] with ``unit_range``, as
the published checkpoints were trained: :mod:`kw.tools.convert_film`), upright, any size: ``forward`` and
:func:`interpolate_pairs` pad the sides to a multiple of ``2 ** (pyramid_levels - 1)`` as FILM does (centred, black)
and crop the output back; flow channels are (x, y) displacements in pixels of their level.
Full size (pyramid 7, fusion 5, specialised 3, sub-levels 4, filters 64, flow filters 32/64/128/256) has
about 34 M parameters, as FILM's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Sequence

import torch
import torch.nn.functional as F
from torch import nn

from kw.interp.config import FilmConfig


def _conv(cin: int, cout: int, k: int = 3, act: bool = True) -> nn.Module:
    layers: List[nn.Module] = [nn.Conv2d(cin, cout, k, padding="same")]
    if act:
        layers.append(nn.LeakyReLU(0.2))
    return nn.Sequential(*layers)


def image_pyramid(image: torch.Tensor, levels: int) -> List[torch.Tensor]:
    """Finest first: ``[image, pool(image), ...]``."""
    pyramid = [image]
    for _ in range(levels - 1):
        pyramid.append(F.avg_pool2d(pyramid[-1], 2))
    return pyramid


def warp(image: torch.Tensor, flow: torch.Tensor) -> torch.Tensor:
    """Backward warp: ``out[y, x] = image[y + flow_y, x + flow_x]`` (bilinear, border padding).
    ``image (B, C, H, W)``, ``flow (B, 2, H, W)`` pixels."""
    b, _, h, w = image.shape
    ys, xs = torch.meshgrid(
        torch.arange(h, device=image.device, dtype=flow.dtype),
        torch.arange(w, device=image.device, dtype=flow.dtype),
        indexing="ij",
    )
    x = (xs + flow[:, 0]) * (2.0 / max(w - 1, 1)) - 1.0
    y = (ys + flow[:, 1]) * (2.0 / max(h - 1, 1)) - 1.0
    return F.grid_sample(image, torch.stack([x, y], dim=-1), mode="bilinear", padding_mode="border", align_corners=True)


class SubTreeExtractor(nn.Module):
    """Two 3x3 convs per level (``filters << level`` channels), 2x pooling between levels."""

    def __init__(self, filters: int, sub_levels: int):
        super().__init__()
        self.blocks = nn.ModuleList()
        cin = 3
        for i in range(sub_levels):
            cout = filters << i
            self.blocks.append(nn.Sequential(_conv(cin, cout), _conv(cout, cout)))
            cin = cout

    def forward(self, image: torch.Tensor, levels: int) -> List[torch.Tensor]:
        out, x = [], image
        for i in range(levels):
            x = self.blocks[i](x)
            out.append(x)
            if i + 1 < levels:
                x = F.avg_pool2d(x, 2)
        return out


class FeatureExtractor(nn.Module):
    """Cascaded, shared-weight feature pyramid."""

    def __init__(self, cfg: FilmConfig):
        super().__init__()
        self.cfg = cfg
        self.subtree = SubTreeExtractor(cfg.filters, cfg.sub_levels)

    def channels(self, level: int) -> int:
        return sum(self.cfg.filters << j for j in range(min(level, self.cfg.sub_levels - 1) + 1))

    def forward(self, pyramid: Sequence[torch.Tensor]) -> List[torch.Tensor]:
        n = len(pyramid)
        subs = [self.subtree(pyramid[i], min(n - i, self.cfg.sub_levels)) for i in range(n)]
        return [
            torch.cat([subs[i - j][j] for j in range(min(i, self.cfg.sub_levels - 1) + 1)], dim=1) for i in range(n)
        ]


class FlowEstimator(nn.Module):
    """``convs`` 3x3 convs, then 1x1 to half the filters and 1x1 to the 2 flow channels."""

    def __init__(self, cin: int, convs: int, filters: int):
        super().__init__()
        layers = []
        for i in range(convs):
            layers.append(_conv(cin if i == 0 else filters, filters))
        layers += [_conv(filters, filters // 2, 1), _conv(filters // 2, 2, 1, act=False)]
        self.net = nn.Sequential(*layers)

    def forward(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([a, b], dim=1))


class PyramidFlow(nn.Module):
    """Residual coarse-to-fine flow: where, for each pixel of ``a``, the matching content of ``b`` is."""

    def __init__(self, cfg: FilmConfig, feature_channels: Sequence[int]):
        super().__init__()
        self.specialised = nn.ModuleList(
            FlowEstimator(2 * feature_channels[i], cfg.flow_convs[i], cfg.flow_filters[i])
            for i in range(cfg.specialized_levels)
        )
        shared_level = cfg.specialized_levels  # coarser levels share one estimator (same channel count)
        self.shared = FlowEstimator(2 * feature_channels[shared_level], cfg.flow_convs[-1], cfg.flow_filters[-1])

    def estimator(self, level: int) -> nn.Module:
        return self.specialised[level] if level < len(self.specialised) else self.shared

    def forward(self, a: Sequence[torch.Tensor], b: Sequence[torch.Tensor]) -> List[torch.Tensor]:
        levels = len(a)
        flow = self.estimator(levels - 1)(a[-1], b[-1])
        flows = [flow]
        for i in reversed(range(levels - 1)):
            flow = 2.0 * F.interpolate(flow, size=a[i].shape[-2:], mode="bilinear", align_corners=False)
            flow = flow + self.estimator(i)(a[i], warp(b[i], flow))
            flows.append(flow)
        return flows[::-1]  # finest first


class Fusion(nn.Module):
    """U-Net decoder from the coarsest fusion level to full resolution; outputs 3 channels."""

    def __init__(self, cfg: FilmConfig, in_channels: Sequence[int]):
        super().__init__()
        self.levels = cfg.fusion_pyramid_levels
        width = [cfg.filters << min(i, cfg.specialized_levels) for i in range(self.levels)]
        # level i upsamples what level i + 1 produced (the coarsest level passes its input through)
        below = [in_channels[-1] if i + 1 == self.levels - 1 else width[i + 1] for i in range(self.levels - 1)]
        # 2x2 conv with TensorFlow's "same" padding (one extra row/column at the bottom/right), as FILM's
        self.up = nn.ModuleList(
            nn.Sequential(nn.ZeroPad2d((0, 1, 0, 1)), nn.Conv2d(below[i], width[i], 2)) for i in range(self.levels - 1)
        )
        self.convs = nn.ModuleList(
            nn.Sequential(_conv(in_channels[i] + width[i], width[i]), _conv(width[i], width[i]))
            for i in range(self.levels - 1)
        )
        self.out = nn.Conv2d(width[0], 3, 1)

    def forward(self, pyramid: Sequence[torch.Tensor]) -> torch.Tensor:
        net = pyramid[-1]
        for i in reversed(range(self.levels - 1)):
            net = F.interpolate(net, size=pyramid[i].shape[-2:], mode="nearest")
            net = self.convs[i](torch.cat([pyramid[i], self.up[i](net)], dim=1))
        return self.out(net)


@dataclass
class Encoded:
    """Per-image pyramids, finest first: ``pyramid[i] (N, 3, H / 2^i, W / 2^i)``, ``features[i] (N, C_i, ...)``."""

    pyramid: List[torch.Tensor]
    features: List[torch.Tensor]

    def select(self, index: torch.Tensor, levels: int | None = None) -> "Encoded":
        """The entries ``index (M,) int64`` (repeats allowed) of the ``levels`` finest levels (default all)."""
        return Encoded(
            [p.index_select(0, index) for p in self.pyramid[:levels]],
            [f.index_select(0, index) for f in self.features[:levels]],
        )

    @staticmethod
    def cat(parts: Sequence["Encoded"]) -> "Encoded":
        return Encoded(
            [torch.cat(level) for level in zip(*(p.pyramid for p in parts))],
            [torch.cat(level) for level in zip(*(p.features for p in parts))],
        )


@dataclass
class PairFlows:
    """Flow pyramids of pairs, finest first, ``(N, 2, H / 2^i, W / 2^i)`` pixels: ``to_first`` lives on the
    second image's grid and points into the first, ``to_second`` the reverse."""

    to_first: List[torch.Tensor]
    to_second: List[torch.Tensor]

    def select(self, index: torch.Tensor) -> "PairFlows":
        return PairFlows(
            [f.index_select(0, index) for f in self.to_first], [f.index_select(0, index) for f in self.to_second]
        )

    @staticmethod
    def cat(parts: Sequence["PairFlows"]) -> "PairFlows":
        return PairFlows(
            [torch.cat(level) for level in zip(*(p.to_first for p in parts))],
            [torch.cat(level) for level in zip(*(p.to_second for p in parts))],
        )


class FILM(nn.Module):
    def __init__(self, cfg: FilmConfig):
        super().__init__()
        self.cfg = cfg
        self.features = FeatureExtractor(cfg)
        feature_channels = [self.features.channels(i) for i in range(cfg.pyramid_levels)]
        self.flow = PyramidFlow(cfg, feature_channels)
        fusion_in = [2 * (3 + feature_channels[i]) + 4 for i in range(cfg.fusion_pyramid_levels)]
        self.fusion = Fusion(cfg, fusion_in)

    def encode(self, images: torch.Tensor) -> Encoded:
        """Image and feature pyramids of ``images (N, 3, H, W)`` (sides divisible by ``2 ** (pyramid_levels - 1)``;
        see :meth:`pad`): what every pair that contains an image reuses."""
        levels = self.cfg.pyramid_levels
        side = 2 ** (levels - 1)
        if images.shape[-1] % side or images.shape[-2] % side:
            raise ValueError(
                f"FILM: image size {tuple(images.shape[-2:])} must be divisible by {side} (pyramid_levels={levels})"
            )
        pyramid = image_pyramid((images + 1) / 2 if self.cfg.unit_range else images, levels)
        return Encoded(pyramid, self.features(pyramid))

    def pair_flows(self, first: Encoded, second: Encoded) -> PairFlows:
        """Bidirectional flow pyramids (finest ``fusion_pyramid_levels`` levels) of ``N`` pairs."""
        fusion = self.cfg.fusion_pyramid_levels
        return PairFlows(
            self.flow(second.features, first.features)[:fusion], self.flow(first.features, second.features)[:fusion]
        )

    def synthesize(self, first: Encoded, second: Encoded, flows: PairFlows, t: torch.Tensor) -> torch.Tensor:
        """Frames at times ``t (N,)`` in (0, 1): warp both inputs to ``t`` and fuse. ``first``, ``second`` and
        ``flows`` hold one entry per output (see :meth:`Encoded.select`)."""
        t = t.view(-1, 1, 1, 1).to(flows.to_first[0].dtype)
        aligned = []
        for i in range(self.cfg.fusion_pyramid_levels):
            back, fwd = flows.to_first[i] * t, flows.to_second[i] * (1 - t)  # FILM's approximation of flows from t
            warped0 = warp(torch.cat([first.pyramid[i], first.features[i]], dim=1), back)
            warped1 = warp(torch.cat([second.pyramid[i], second.features[i]], dim=1), fwd)
            aligned.append(torch.cat([warped0, warped1, back, fwd], dim=1))
        out = self.fusion(aligned)
        return out * 2 - 1 if self.cfg.unit_range else out

    def pad(self, images: torch.Tensor) -> tuple:
        """``images`` padded to the pyramid's multiple, and the ``(top, left, height, width)`` to crop back.
        As FILM's ``_pad_to_align``: centred, with black (-1 here, 0 in FILM's [0, 1] images)."""
        side = 2 ** (self.cfg.pyramid_levels - 1)
        h, w = images.shape[-2:]
        dh, dw = -h % side, -w % side
        if not dh and not dw:
            return images, (0, 0, h, w)
        padded = F.pad(images, (dw // 2, dw - dw // 2, dh // 2, dh - dh // 2), value=-1.0)
        return padded, (dh // 2, dw // 2, h, w)

    def forward(self, first: torch.Tensor, second: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Frame at time ``t (B,)`` in (0, 1) between ``first`` (t = 0) and ``second`` (t = 1); any size."""
        (first, (top, left, h, w)), (second, _) = self.pad(first), self.pad(second)
        enc0, enc1 = self.encode(first), self.encode(second)
        return self.synthesize(enc0, enc1, self.pair_flows(enc0, enc1), t)[..., top : top + h, left : left + w]


def ssim_loss(x: torch.Tensor, y: torch.Tensor, window: int = 7) -> torch.Tensor:
    """1 - mean SSIM with a box window, on images in [-1, 1] (rescaled to [0, 1])."""
    x, y = (x + 1) / 2, (y + 1) / 2
    pool = lambda z: F.avg_pool2d(z, window, stride=1, padding=window // 2, count_include_pad=False)  # noqa: E731
    mx, my = pool(x), pool(y)
    vx, vy, cxy = pool(x * x) - mx**2, pool(y * y) - my**2, pool(x * y) - mx * my
    c1, c2 = 0.01**2, 0.03**2
    ssim = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx**2 + my**2 + c1) * (vx + vy + c2))
    return 1 - ssim.mean()


def film_loss(model: FILM, batch, ssim_weight: float = 0.2) -> torch.Tensor:
    """L1 + ``ssim_weight`` x (1 - SSIM). FILM adds VGG perceptual and Gram (style) losses, whose VGG weights
    cannot be downloaded here; SSIM is the weight-free structural term that stands in for them."""
    pred = model(batch["first"], batch["second"], batch["t"])
    return F.l1_loss(pred, batch["middle"]) + ssim_weight * ssim_loss(pred, batch["middle"])


@torch.no_grad()
def interpolate_pairs(
    model: FILM, images: torch.Tensor, pairs: torch.Tensor, times: torch.Tensor, chunk: int = 64
) -> torch.Tensor:
    """In-between frames ``(M, 3, H, W)``, clamped to [-1, 1]: output ``m`` lies at time ``times[m]`` in (0, 1)
    between ``images[pairs[m, 0]]`` (t = 0) and ``images[pairs[m, 1]]`` (t = 1).

    ``images (N, 3, H, W)``; ``pairs (M, 2) int64``; ``times (M,)``. Each image is encoded once and each distinct
    pair's flows are computed once; at most ``chunk`` images are encoded, ``chunk`` pairs flowed and ``chunk``
    frames warped and fused at a time, which bounds the activations' memory. The encodings of all ``N`` images
    (their fusion levels) and the flows of all distinct pairs are held until the end. Equal, within float
    rounding, to ``model(images[pairs[:, 0]], images[pairs[:, 1]], times)``.
    """
    if chunk < 1:
        raise ValueError(f"interpolate_pairs: chunk={chunk} must be >= 1")
    if len(pairs) == 0:
        return images.new_zeros((0, *images.shape[1:]))
    pairs = pairs.to(images.device, torch.int64)
    images, (top, left, h, w) = model.pad(images)
    fusion = model.cfg.fusion_pyramid_levels
    used, image_of = torch.unique(pairs, return_inverse=True)  # encode only the images some pair uses
    encoded = Encoded.cat(
        [model.encode(images.index_select(0, used[i : i + chunk])) for i in range(0, len(used), chunk)]
    )
    distinct, pair_of = torch.unique(image_of, dim=0, return_inverse=True)
    flows = PairFlows.cat(
        [
            model.pair_flows(encoded.select(distinct[i : i + chunk, 0]), encoded.select(distinct[i : i + chunk, 1]))
            for i in range(0, len(distinct), chunk)
        ]
    )
    encoded = encoded.select(torch.arange(len(used), device=images.device), fusion)  # coarse levels: flows only
    times = times.to(images.device, images.dtype)
    out = []
    for i in range(0, len(pairs), chunk):
        ends = image_of[i : i + chunk]
        frames = model.synthesize(
            encoded.select(ends[:, 0]),
            encoded.select(ends[:, 1]),
            flows.select(pair_of[i : i + chunk]),
            times[i : i + chunk],
        )
        out.append(frames[..., top : top + h, left : left + w].clamp(-1, 1))
    return torch.cat(out)


def interpolate(model: FILM, first: torch.Tensor, second: torch.Tensor, count: int) -> torch.Tensor:
    """``count`` evenly spaced in-between frames ``(count, 3, H, W)`` for one pair ``(3, H, W)``."""
    t = torch.arange(1, count + 1, device=first.device, dtype=first.dtype) / (count + 1)
    pairs = torch.tensor([[0, 1]], dtype=torch.int64).expand(max(count, 0), 2)
    return interpolate_pairs(model, torch.stack([first, second]), pairs, t, chunk=max(count, 1))


def load_film_weights(model: FILM, path: str) -> FILM:
    """Start from a safetensors file with this module's parameter names (no pickle); '' keeps random init."""
    if not path:
        return model
    from safetensors.torch import load_file

    from kw.errors import InputError
    from kw.weights import weights_file

    missing, unexpected = model.load_state_dict(
        load_file(weights_file("train_interp.model.weights", path)), strict=False
    )
    if missing or unexpected:
        raise InputError(
            f"{path}: does not match this FILM config (missing {missing[:3]}..., unexpected {unexpected[:3]}...)"
        )
    return model
