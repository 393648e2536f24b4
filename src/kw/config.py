"""Strict loading of stage configurations from ``params.yaml``.

Each stage's config is a dataclass beside the code that reads it (``kw.data.config``, ``kw.keyframes.config``,
``kw.training.config``, ``kw.gaps.config``, ``kw.interp.config``, ``kw.generator.config``, ``kw.rollout.config``);
its field defaults are the only defaults (``kw.tools.params`` registers them with hydra as the schema that
``conf/`` overrides). Loading is strict: an unknown key, a value of the wrong type or an out-of-range value raises
:class:`ConfigError` naming the file, the dotted key and the offending value. Structure and types are checked by
OmegaConf's structured configs; value ranges by each dataclass's ``__post_init__`` (with :func:`check`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping, Type, TypeVar

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from kw.errors import InputError

T = TypeVar("T")


class ConfigError(InputError):
    """A parameter is unknown, of the wrong type or out of range."""


def check(cond: bool, key: str, value: Any, why: str) -> None:
    """Raise ``ConfigError("key=value: why")`` unless ``cond``."""
    if not cond:
        raise ConfigError(f"{key}={value!r}: {why}")


def structured(cls: Type[T], values: Mapping[str, Any], section: str, source: str = "params") -> T:
    """Build dataclass ``cls`` from ``values`` (section ``section`` of ``source``), strictly."""
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.create(dict(values)))
        built = OmegaConf.to_object(merged)
        check_finite_floats(built)
        return built  # type: ignore[return-value]
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or getattr(err, "key", None) or "?"
        msg = str(getattr(err, "msg", err)).splitlines()[0]
        raise ConfigError(f"{source}: {section}.{key}: {msg}") from None
    except InputError as err:  # a range check in __post_init__: its key is relative to the section
        text = str(err)
        raise ConfigError(f"{source}: {text if text.startswith(section + '.') else section + '.' + text}") from None


def check_finite_floats(cfg: Any, prefix: str = "") -> None:
    """Every float of config ``cfg`` (nested dataclasses and lists too) is finite: NaN or inf passes every range
    check (``nan >= 1`` is False, but so is ``nan < 1``) and would only surface as a diverged loss or black frames.
    Raises an :class:`InputError` naming the key, relative to the section."""
    import math

    for f in dataclasses.fields(cfg):
        value, key = getattr(cfg, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            check_finite_floats(value, f"{key}.")
            continue
        for item in value if isinstance(value, (list, tuple)) else [value]:
            if isinstance(item, float) and not math.isfinite(item):
                raise InputError(f"{key}={value}: must be a finite number")


def read_params(path: str | Path = "params.yaml") -> dict:
    """The whole params file as a dict (DVC runs stages from the repository root)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found (run from the repository root, or `make params`)")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: not valid YAML ({' '.join(str(err).split())})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


WEIGHT_PATH_FIELDS = ("weights", "pretrained")  # path-valued fields of model configs (see kw.weights)


def check_local_paths(cfg: Any, section: str, source: str = "params") -> None:
    """Every set ``weights``/``pretrained`` field of ``cfg`` (nested too) must exist: a stage about to run checks
    this before touching data, so a missing weights folder in ``full`` fails at once, in one line."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            check_local_paths(value, f"{section}.{f.name}", source)
        elif f.name in WEIGHT_PATH_FIELDS and value and not Path(value).exists():
            raise ConfigError(
                f"{source}: {section}.{f.name}={value!r}: not found (place the local weights there; "
                "nothing is downloaded)"
            )


def weight_paths(cfg: Any) -> list:
    """The set ``weights``/``pretrained`` paths of ``cfg`` (nested too), in field order."""
    out = []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out += weight_paths(value)
        elif f.name in WEIGHT_PATH_FIELDS and value:
            out.append(value)
    return out


def load_section(cls: Type[T], section: str, path: str | Path = "params.yaml", check_paths: bool = True) -> T:
    """Read section ``section`` (dotted for a sub-section, e.g. ``train_vae.model``) of the params file into
    ``cls``, strictly, and (unless ``check_paths`` is false) check that the weights it names exist."""
    values: Any = read_params(path)
    for depth, name in enumerate(section.split(".")):
        where = ".".join(section.split(".")[: depth + 1])
        if not isinstance(values, Mapping) or name not in values:
            raise ConfigError(f"{path}: section {where!r} is missing")
        values = values[name]
    if not isinstance(values, Mapping):
        raise ConfigError(f"{path}: section {section!r} must be a mapping, got {values!r}")
    cfg = structured(cls, values, section, str(path))
    if check_paths:
        check_local_paths(cfg, section, str(path))
    return cfg


def as_dict(cfg: Any) -> dict:
    """A config dataclass as plain data (for meta.json)."""
    return dataclasses.asdict(cfg)
