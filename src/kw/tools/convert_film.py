"""Convert the published FILM checkpoints to :class:`kw.interp.film.FILM`'s parameter names (strict, no pickle).

Two sources, both the ``film_net`` architecture (pyramid 7, fusion 5, specialised 3, sub-levels 4, filters 64,
flow convs 3/3/3/3, flow filters 32/64/128/256; the Style, L1 and VGG checkpoints differ only in their values):

- ``kind="tf"``: the official TF2 SavedModels (``film_net/{Style,L1,VGG}/saved_model``) from the Google Drive folder
  linked in https://github.com/google-research/frame-interpolation's README ("Pre-trained Models"). Reading a
  SavedModel needs TensorFlow, which this project does not install: dump its variables once, where TF is installed::

    python -c "import numpy as np, tensorflow as tf; m = tf.saved_model.load('film_net/Style/saved_model'); \\
    np.savez('film_net_style_tf.npz', **{v.name: v.numpy() for v in m.keras_api.variables})"

  Names are Keras variable names (``feat_net/sub_extractor/cfeat_conv_0/kernel:0``; the ``:0`` is optional),
  kernels HWIO ``(kh, kw, in, out)``, transposed here to OIHW.
- ``kind="port"``: dajes/frame-interpolation-pytorch's TorchScript ``film_net_fp32.pt`` (or ``_fp16``) from
  https://github.com/dajes/frame-interpolation-pytorch/releases, a copy of the TF weights (its ``export.py``) in
  OIHW. A ``.pt`` archive is not opened here (``kw`` deserialises no pickle-based format; see
  :mod:`kw.weights`): on a file you trust, turn it into safetensors once::

    python -c "import torch; from safetensors.torch import save_file; \\
    sd = torch.jit.load('film_net_fp32.pt', map_location='cpu').state_dict(); \\
    save_file({k: v.float().contiguous() for k, v in sd.items()}, 'film_net_port.safetensors')"

Mapping (``S`` = specialized_levels, ``F`` = fusion_pyramid_levels; ``.weight``/``.bias`` <- TF ``/kernel``/``/bias``)::

  ours                          tf                                         port
  features.subtree.blocks.i.j.0 feat_net/sub_extractor/cfeat_conv_{2i+j}   extract.extract_sublevels.convs.i.j.0
  flow.specialised.i.net.k.0    predict_flow/flow_predictor_i/conv_k       predict_flow._predictors.{S-1-i}._convs.k.0
  flow.shared.net.k.0           predict_flow/flow_predictor_shared/conv_k  predict_flow._predictor._convs.k.0
  fusion.up.l.1       (2x2)     fusion/conv2d_{3l}                         fuse.convs.{F-2-l}.0.0
  fusion.convs.l.j.0  (3x3)     fusion/conv2d_{3l+1+j}                     fuse.convs.{F-2-l}.{1+j}.0
  fusion.out          (1x1)     fusion/conv2d_{3(F-1)}                     fuse.output_conv

FILM's fusion convs are unnamed Keras layers (``conv2d``, ``conv2d_1``, ...; ``conv2d`` counts as 0), numbered in
creation order: level 0's (2x2, 3x3, 3x3), level 1's, ..., then the output conv; the numbers are taken relative to
the smallest one present. Layer for layer the architectures agree (34,436,667 parameters). Two conventions differ and
are NOT folded into the weights: the published models take and return RGB in [0, 1], padded with 0 (this module's
FILM takes [-1, 1]; ``FilmConfig.unit_range`` maps it to [0, 1] inside the network and back, and the ``full``
profile sets it), and the official
``film_net`` ignores ``t`` (always 0.5; FILM reaches other times by recursive midpoints), so the weights were
trained at t = 0.5 only.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Callable, Dict, Mapping, Optional

import numpy as np
import torch

from kw.errors import InputError
from kw.interp.config import FilmConfig

KINDS = ("tf", "port")
FILM_NET = dict(
    pyramid_levels=7,
    fusion_pyramid_levels=5,
    specialized_levels=3,
    sub_levels=4,
    filters=64,
    flow_convs=[3, 3, 3, 3],
    flow_filters=[32, 64, 128, 256],
)  # every published checkpoint
_W = {"kernel": "weight", "bias": "bias", "weight": "weight"}
_PICKLED = (".pt", ".pth", ".bin", ".ckpt", ".pkl", ".jit")


def film_net_config(**overrides) -> FilmConfig:
    """The published checkpoints' :class:`FilmConfig`."""
    return FilmConfig(**{**FILM_NET, **overrides})


def _fusion(cfg: FilmConfig, index: int, param: str) -> Optional[str]:
    """Our name of fusion conv ``index`` in FILM's creation order (per level: 2x2, 3x3, 3x3; then the output)."""
    last = 3 * (cfg.fusion_pyramid_levels - 1)
    if index == last:
        return f"fusion.out.{param}"
    if not 0 <= index < last:
        return f"fusion conv #{index} (of {last + 1})"
    level, j = divmod(index, 3)
    return f"fusion.up.{level}.1.{param}" if j == 0 else f"fusion.convs.{level}.{j - 1}.0.{param}"


def _tf_rule(names, cfg: FilmConfig) -> Callable[[str], Optional[str]]:
    fuse_re = re.compile(r"fusion/conv2d(?:_(\d+))?/(kernel|bias)(?::0)?")
    numbers = [int(m.group(1) or 0) for m in map(fuse_re.fullmatch, names) if m]
    offset = min(numbers, default=0)

    def rule(name: str) -> Optional[str]:
        m = re.fullmatch(r"feat_net/sub_extractor/cfeat_conv_(\d+)/(kernel|bias)(?::0)?", name)
        if m:
            n = int(m.group(1))
            return f"features.subtree.blocks.{n // 2}.{n % 2}.0.{_W[m.group(2)]}"
        m = re.fullmatch(r"predict_flow/flow_predictor_(\d+|shared)/conv_(\d+)/(kernel|bias)(?::0)?", name)
        if m:
            owner = "flow.shared" if m.group(1) == "shared" else f"flow.specialised.{int(m.group(1))}"
            return f"{owner}.net.{int(m.group(2))}.0.{_W[m.group(3)]}"
        m = fuse_re.fullmatch(name)
        if m:
            return _fusion(cfg, int(m.group(1) or 0) - offset, _W[m.group(2)])
        return None

    return rule


def _port_rule(names, cfg: FilmConfig) -> Callable[[str], Optional[str]]:
    spec, up = cfg.specialized_levels, cfg.fusion_pyramid_levels - 1

    def rule(name: str) -> Optional[str]:
        m = re.fullmatch(r"extract\.extract_sublevels\.convs\.(\d+)\.(\d+)\.0\.(weight|bias)", name)
        if m:
            return f"features.subtree.blocks.{int(m.group(1))}.{int(m.group(2))}.0.{m.group(3)}"
        m = re.fullmatch(r"predict_flow\._predictor\._convs\.(\d+)\.0\.(weight|bias)", name)
        if m:
            return f"flow.shared.net.{int(m.group(1))}.0.{m.group(2)}"
        m = re.fullmatch(r"predict_flow\._predictors\.(\d+)\._convs\.(\d+)\.0\.(weight|bias)", name)
        if m:  # stored coarse to fine
            return f"flow.specialised.{spec - 1 - int(m.group(1))}.net.{int(m.group(2))}.0.{m.group(3)}"
        m = re.fullmatch(r"fuse\.convs\.(\d+)\.(\d+)\.0\.(weight|bias)", name)
        if m and int(m.group(2)) < 3:  # stored coarse to fine
            return _fusion(cfg, 3 * (up - 1 - int(m.group(1))) + int(m.group(2)), m.group(3))
        m = re.fullmatch(r"fuse\.output_conv\.(weight|bias)", name)
        return f"fusion.out.{m.group(1)}" if m else None

    return rule


def detect_kind(names) -> str:
    """``"tf"`` or ``"port"`` from the tensor names, else an InputError."""
    names = list(names)
    tf_like = any(n.startswith(("feat_net/", "predict_flow/", "fusion/")) for n in names)
    port_like = any(n.startswith(("extract.", "predict_flow.", "fuse.")) for n in names)
    if tf_like == port_like:
        raise InputError(
            f"cannot tell the checkpoint kind from its {len(names)} tensor names "
            f"(e.g. {names[:2]}): pass kind='tf' or kind='port'"
        )
    return "tf" if tf_like else "port"


def _as_tensor(value) -> torch.Tensor:
    if isinstance(value, torch.Tensor):
        return value.detach().to("cpu", torch.float32)
    return torch.from_numpy(np.array(value, dtype=np.float32))


def convert_state(
    source: Mapping[str, "np.ndarray | torch.Tensor"], kind: str, cfg: FilmConfig
) -> Dict[str, torch.Tensor]:
    """``source`` (names and layout of ``kind``) as float32 tensors named and shaped like ``FILM(cfg).state_dict()``.

    Strict: a source tensor that fills no parameter, a parameter left unfilled, two tensors for one parameter or
    a shape mismatch is an :class:`InputError` (a ``ValueError``) naming the first offender.
    """
    from kw.interp.film import FILM

    if kind not in KINDS:
        raise InputError(f"kind={kind!r}: must be one of {KINDS}")
    with torch.device("meta"):
        expected = {k: tuple(v.shape) for k, v in FILM(cfg).state_dict().items()}
    names = sorted(source)
    rule = (_tf_rule if kind == "tf" else _port_rule)(names, cfg)
    out: Dict[str, torch.Tensor] = {}
    origin: Dict[str, str] = {}
    unused = [(n, rule(n)) for n in names if rule(n) not in expected]
    if unused:
        name, target = unused[0]
        why = f"would fill {target}, which this FilmConfig lacks" if target else f"matches no {kind} FILM layer name"
        more = f"; {len(unused) - 1} more unused" if len(unused) > 1 else ""
        raise InputError(f"unused source tensor {name!r} ({why}){more}")
    for name in names:
        target = rule(name)
        if target in origin:
            raise InputError(f"source tensors {origin[target]!r} and {name!r} both map to {target}")
        value = _as_tensor(source[name])
        if kind == "tf" and target.endswith(".weight"):
            if value.dim() != 4:
                raise InputError(
                    f"shape mismatch: {name!r} {tuple(value.shape)} is not a 4-D HWIO kernel "
                    f"(for {target} {expected[target]})"
                )
            value = value.permute(3, 2, 0, 1)  # HWIO -> OIHW
        if tuple(value.shape) != expected[target]:
            raise InputError(
                f"shape mismatch: {name!r} gives {target} shape {tuple(value.shape)}, "
                f"this FilmConfig needs {expected[target]}"
            )
        out[target], origin[target] = value.contiguous(), name
    missing = [k for k in expected if k not in out]
    if missing:
        raise InputError(
            f"unfilled parameter {missing[0]} {expected[missing[0]]}: no {kind} source tensor maps "
            f"to it; {len(missing) - 1} more unfilled"
        )
    return {k: out[k] for k in expected}


def read_source(src: Path) -> Dict[str, torch.Tensor]:
    """A ``.npz`` (no pickle) or ``.safetensors`` file as ``{name: tensor}``; pickle-based formats are refused."""
    src = Path(src)
    if not src.is_file():
        raise InputError(f"{src}: checkpoint not found")
    if src.suffix == ".npz":
        with np.load(src, allow_pickle=False) as data:
            return {k: torch.from_numpy(np.array(data[k])) for k in data.files}
    if src.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(src))
    if src.suffix in _PICKLED:
        raise InputError(
            f"{src}: pickle/TorchScript archives are not opened here (loading them can run code); "
            "convert a trusted one to .safetensors with the one-liner in "
            "kw.tools.convert_film's docstring"
        )
    raise InputError(f"{src}: unknown checkpoint format {src.suffix!r} (expected .npz or .safetensors)")


def convert_file(src: Path, dest: Path, kind: Optional[str] = None, cfg: Optional[FilmConfig] = None) -> Path:
    """Convert ``src`` (``kind`` guessed from its names when None; ``cfg`` defaults to :data:`FILM_NET`), check it
    loads strictly into ``FILM(cfg)`` and write ``dest`` (safetensors) atomically (temporary sibling, renamed)."""
    from safetensors.torch import save_file

    from kw.interp.film import FILM
    from kw.io import atomic_path

    cfg = cfg or film_net_config()
    source = read_source(src)
    try:
        kind = kind or detect_kind(source)
        state = convert_state(source, kind, cfg)
    except InputError as err:  # name the file the tensors came from
        raise InputError(f"{src}: {err}") from None
    FILM(cfg).load_state_dict(state, strict=True)
    with atomic_path(dest) as tmp:
        save_file(state, str(tmp), metadata={"format": "pt", "converted_from": Path(src).name, "source_kind": kind})
    return Path(dest)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m kw.tools.convert_film", description=__doc__.split("\n")[0])
    parser.add_argument("src", type=Path, help="a .npz of TF variables or a .safetensors of the port's state_dict")
    parser.add_argument("dest", type=Path, help="output .safetensors (e.g. weights/film/film_net_style.safetensors)")
    parser.add_argument("--kind", choices=KINDS, default=None, help="source layout (default: from the names)")
    args = parser.parse_args(argv)
    print(convert_file(args.src, args.dest, args.kind))


if __name__ == "__main__":
    main()
