"""``params.yaml``: its schema (every stage's config, with the only copy of the defaults), its hydra composition
from ``conf/``, and its validation.

The schema :class:`Params` gathers the stage configs that live beside their code (``kw.<step>.config``); it is
registered with hydra's ConfigStore as ``kw_schema``, the first entry of ``conf/config.yaml``'s defaults list, so
``conf/`` holds no defaults of its own: ``conf/profile/<name>.yaml`` (``tiny``, ``smoke``, ``full``) overrides
what a profile changes. ``dvc exp run -S key=value`` composes the same way (DVC's hydra integration, enabled in
``.dvc/config``); DVC finds the schema through ``hydra_plugins/kw_schema.py`` (hydra's plugin scan on DVC's
plugins path, the repository root). Plain ``dvc repro`` reads the committed ``params.yaml`` as it is:
``kw params --output params.yaml`` (``make params``) rewrites it, refused while a DVC command holds the
repository's lock; ``kw params key=value`` only prints the composition. A test fails when it differs from the
composed default. The text is produced exactly as DVC produces it (``OmegaConf.to_yaml`` of the resolved
composition), so the two never disagree by formatting.

Composition checks structure and types (an unknown key or a string for an int fails); :func:`validate` then
checks every section's values as the stage that reads it will (``rollout.guidance_scale=0.5`` fails here, not an
hour later in rollout).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import yaml

from kw.config import ConfigError, structured
from kw.data.config import DataConfig, PrepareConfig
from kw.simulation.config import SimulateConfig
from kw.gaps.config import TrainGapConfig
from kw.generator.config import TrainGeneratorConfig, TrainVaeConfig
from kw.interp.config import TrainInterpConfig
from kw.keyframes.config import KeyframesConfig, check_keyframe_ratio
from kw.keyframes.rdp import keyframe_count
from kw.tools.launch import LaunchConfig
from kw.report.config import ReportConfig
from kw.rollout.config import RolloutConfig

CONFIG_NAME = "config"
SCHEMA_NAME = "kw_schema"


NO_WEIGHTS = "src/kw/weights.py"  # the dep of a model with no pretrained weights: its loader, already a dep


def weights_dep(path: str) -> str:
    """What ``dvc.yaml`` lists for a weights param: the weights (file or folder), or :data:`NO_WEIGHTS`."""
    return str(path) if path else NO_WEIGHTS


def _register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("kw.weights_dep"):
        OmegaConf.register_new_resolver("kw.weights_dep", weights_dep)


_register_resolvers()


@dataclass
class WeightDeps:
    """The pretrained weights each stage reads, as ``dvc.yaml`` deps (section ``weight_deps``, derived when params
    are composed; never set by hand). DVC hashes them by content, so replacing a weights file in place makes the
    stages that use it out of date, and a path outside the repository is an external dependency."""

    gap: str = "${kw.weights_dep:${train_gap.model.weights}}"  # train_gap
    interp: str = "${kw.weights_dep:${train_interp.model.weights}}"  # train_interp
    vae: str = "${kw.weights_dep:${train_vae.model.pretrained}}"  # train_vae, train_generator, rollout
    generator: str = "${kw.weights_dep:${train_generator.model.pretrained}}"  # train_generator, rollout


WEIGHT_SOURCES = {
    "gap": ("train_gap", "weights"),
    "interp": ("train_interp", "weights"),
    "vae": ("train_vae", "pretrained"),
    "generator": ("train_generator", "pretrained"),
}


@dataclass
class Params:
    """Everything ``params.yaml`` holds; each stage reads only its own section(s) (see ``dvc.yaml``)."""

    profile: str = "base"  # the profile composed in (conf/profile/<name>.yaml); informational
    # Share of each 81-frame episode generated as key frames (paper: 0.1 / 0.2 / 0.4; 1.0 = frame-to-frame).
    keyframe_ratio: float = 0.2
    # where the demonstrations come from (simulate | libero | lerobot)
    data: DataConfig = field(default_factory=DataConfig)
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    prepare: PrepareConfig = field(default_factory=PrepareConfig)
    keyframes: KeyframesConfig = field(default_factory=KeyframesConfig)
    train_gap: TrainGapConfig = field(default_factory=TrainGapConfig)
    train_interp: TrainInterpConfig = field(default_factory=TrainInterpConfig)
    train_vae: TrainVaeConfig = field(default_factory=TrainVaeConfig)
    train_generator: TrainGeneratorConfig = field(default_factory=TrainGeneratorConfig)
    rollout: RolloutConfig = field(default_factory=RolloutConfig)
    report: ReportConfig = field(default_factory=ReportConfig)
    launch: LaunchConfig = field(default_factory=LaunchConfig)  # how the trainings and the rollout start
    weight_deps: WeightDeps = field(default_factory=WeightDeps)  # derived: what dvc.yaml lists as weights deps


def register_schema() -> None:
    """Store :class:`Params` in hydra's ConfigStore as ``kw_schema`` (idempotent)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=SCHEMA_NAME, node=Params)


def find_repo(start: str | Path | None = None) -> Path:
    """The keyworld repository ``start`` (default: the working directory) is in: the nearest folder at or above it
    with ``dvc.yaml`` and ``conf/config.yaml``. Never another checkout (such as the one the package was installed
    from): outside a repository this raises :class:`InputError`."""
    from kw.errors import InputError

    here = Path(start or Path.cwd()).resolve()
    for folder in (here, *here.parents):
        if (folder / "dvc.yaml").is_file() and (folder / "conf" / f"{CONFIG_NAME}.yaml").is_file():
            return folder
    raise InputError(
        f"{here}: not in a keyworld repository (no dvc.yaml with conf/{CONFIG_NAME}.yaml here or "
        "above); cd into one or pass --repo"
    )


def default_config_dir() -> Path:
    """``conf/`` of the repository the working directory is in (:func:`find_repo`)."""
    return find_repo() / "conf"


def compose_params(overrides: Sequence[str] = (), config_dir: str | Path | None = None) -> str:
    """The YAML text of ``params.yaml`` composed from ``config_dir`` with hydra ``overrides``. A bad override or
    profile key raises :class:`ConfigError` in one line."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    register_schema()
    config_dir = Path(config_dir or default_config_dir()).resolve()
    try:
        with initialize_config_dir(config_dir=str(config_dir), version_base=None):
            cfg = compose(config_name=CONFIG_NAME, overrides=list(overrides))
        OmegaConf.resolve(cfg)
    except (HydraException, OmegaConfBaseException) as err:
        raise ConfigError(f"{config_dir}: {_first_line(err)}") from None
    return OmegaConf.to_yaml(cfg)


def _first_line(err: BaseException) -> str:
    """Hydra nests the cause ("Could not override 'x'. ... Key 'y' is not in struct"): keep both, on one line."""
    parts = []
    while err is not None:
        text = " ".join(str(err).split("\n")[0].split())
        if text and text not in parts:
            parts.append(text)
        err = err.__cause__
    return "; ".join(parts)


def validate(text: str, source: str = "params") -> Params:
    """Check the composed ``text`` section by section, exactly as the stages will load it."""
    values = yaml.safe_load(text) or {}
    known = {f.name for f in dataclasses.fields(Params)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(
            f"{source}: {unknown[0]}={values[unknown[0]]!r}: unknown key; expected one of {sorted(known)}"
        )
    check_keyframe_ratio(values.get("keyframe_ratio"))
    sections = {}
    for f in dataclasses.fields(Params):
        if f.default_factory is dataclasses.MISSING:  # a scalar (profile, keyframe_ratio), not a section
            continue
        if not isinstance(values.get(f.name), dict):
            raise ConfigError(f"{source}: section {f.name!r} is missing")
        sections[f.name] = structured(f.default_factory, values[f.name], f.name, source)
    for name, (section, key) in WEIGHT_SOURCES.items():
        expected = weights_dep(getattr(getattr(sections[section], "model"), key))
        if getattr(sections["weight_deps"], name) != expected:
            raise ConfigError(
                f"{source}: weight_deps.{name}={getattr(sections['weight_deps'], name)!r}: is derived "
                f"from {section}.model.{key} ({expected!r}); set that instead"
            )
    try:  # the key-frame count the ratio gives at the prepared length, as the keyframes stage will compute it
        keyframe_count(
            float(values["keyframe_ratio"]), sections["prepare"].frames, sections["keyframes"].frame_multiple
        )
    except ValueError as err:
        raise ConfigError(f"{source}: {err}") from None
    return Params(profile=str(values.get("profile")), keyframe_ratio=float(values["keyframe_ratio"]), **sections)
