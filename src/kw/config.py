"""Typed, validated stage configurations.

Each pipeline stage reads one section of ``params.yaml`` (composed by hydra from ``conf/``) into a dataclass
declared here. Loading is strict: an unknown key, a value of the wrong type or an out-of-range value raises
:class:`ConfigError` naming the file, the dotted key and the offending value. Structure and types are checked
by OmegaConf's structured configs; value ranges by each dataclass's ``__post_init__``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, List, Mapping, Type, TypeVar

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from kw.errors import InputError

T = TypeVar("T")

LIBERO_SUITES = ("libero_90", "libero_10", "libero_goal", "libero_object", "libero_spatial")
FLIP_MODES = ("rot180", "vflip", "none")
BAD_EPISODE_POLICIES = ("raise", "skip")
SELECTIONS = ("rdp", "uniform")
SIM_BACKENDS = ("robosuite", "procedural")


class ConfigError(InputError):
    """A parameter is unknown, of the wrong type or out of range."""


def _check(cond: bool, key: str, value: Any, why: str) -> None:
    if not cond:
        raise ConfigError(f"{key}={value!r}: {why}")


@dataclass
class SimulateConfig:
    """Embedded data source written in the LIBERO HDF5 schema (section ``simulate``)."""

    # robosuite: physically simulated Panda demos (the ``sim`` extra), minutes; procedural: numpy/OpenCV
    # drawings, seconds, for tests and smoke runs. Both write the same LIBERO schema.
    backend: str = "robosuite"
    seed: int = 0
    train_tasks: int = 6  # task files in the training suite (libero_90)
    eval_tasks: int = 2  # task files in each of the four held-out suites
    demos_per_task: int = 10  # demos per training task file
    eval_demos_per_task: int = 10  # demos per held-out task file
    image_size: int = 128  # LIBERO stores 128x128 renders
    # Demo length in control steps. procedural: the raw length range; robosuite: attempts shorter than
    # min_steps are rejected (their no-op-free part could be under prepare's 81 frames), max_steps is unused.
    min_steps: int = 110
    max_steps: int = 160
    workers: int = 2  # robosuite: worker processes, one simulator each (results do not depend on it)

    def __post_init__(self) -> None:
        _check(self.backend in SIM_BACKENDS, "simulate.backend", self.backend, f"expected one of {SIM_BACKENDS}")
        for name in ("train_tasks", "eval_tasks", "demos_per_task", "eval_demos_per_task", "workers"):
            _check(getattr(self, name) >= 1, f"simulate.{name}", getattr(self, name), "must be >= 1")
        _check(self.image_size >= 32, "simulate.image_size", self.image_size, "must be >= 32")
        _check(40 <= self.min_steps <= self.max_steps, "simulate.min_steps", self.min_steps,
               f"must satisfy 40 <= min_steps <= max_steps ({self.max_steps})")


@dataclass
class PrepareConfig:
    """LIBERO demos -> fixed-length episodes (section ``prepare``)."""

    frames: int = 81  # frames per prepared episode (paper: 81 at 16 Hz)
    fps: int = 16  # rate recorded for the resampled clip
    height: int = 64
    width: int = 64
    camera: str = "agentview_rgb"
    flip: str = "rot180"  # LIBERO renders are upside down; WorldVLA rotates them by 180 degrees
    noop_threshold: float = 1e-4  # ||action[:6]|| below this, with an unchanged gripper command, is a no-op
    min_steps: int = 81  # episodes with fewer steps after no-op removal are dropped (no frame is repeated)
    train_suites: List[str] = field(default_factory=lambda: ["libero_90"])
    eval_suites: List[str] = field(default_factory=lambda: ["libero_10", "libero_goal", "libero_object",
                                                            "libero_spatial"])
    on_bad_episode: str = "raise"  # raise: stop with the file/demo/key; skip: count it in meta.json
    compression: int = 4  # gzip level of the prepared HDF5 frames

    def __post_init__(self) -> None:
        _check(self.frames >= 2, "prepare.frames", self.frames, "must be >= 2")
        _check(self.fps >= 1, "prepare.fps", self.fps, "must be >= 1")
        for name in ("height", "width"):
            v = getattr(self, name)
            _check(v >= 16 and v % 16 == 0, f"prepare.{name}", v,
                   "must be a positive multiple of 16 (the video VAE downsamples by 8 and patches by 2)")
        _check(self.camera in ("agentview_rgb", "eye_in_hand_rgb"), "prepare.camera", self.camera,
               "expected agentview_rgb or eye_in_hand_rgb")
        _check(self.flip in FLIP_MODES, "prepare.flip", self.flip, f"expected one of {FLIP_MODES}")
        _check(0.0 <= self.noop_threshold < 1.0, "prepare.noop_threshold", self.noop_threshold,
               "must be in [0, 1)")
        _check(self.min_steps >= self.frames, "prepare.min_steps", self.min_steps,
               f"must be >= prepare.frames ({self.frames}) so that no frame is repeated")
        _check(len(self.train_suites) > 0, "prepare.train_suites", self.train_suites, "must not be empty")
        overlap = set(self.train_suites) & set(self.eval_suites)
        _check(not overlap, "prepare.eval_suites", self.eval_suites, f"overlaps train_suites in {sorted(overlap)}")
        _check(self.on_bad_episode in BAD_EPISODE_POLICIES, "prepare.on_bad_episode", self.on_bad_episode,
               f"expected one of {BAD_EPISODE_POLICIES}")
        _check(0 <= self.compression <= 9, "prepare.compression", self.compression, "gzip level must be 0..9")


def structured(cls: Type[T], values: Mapping[str, Any], section: str, source: str = "params") -> T:
    """Build dataclass ``cls`` from ``values`` (section ``section`` of ``source``), strictly."""
    try:
        merged = OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.create(dict(values)))
        return OmegaConf.to_object(merged)  # type: ignore[return-value]
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or getattr(err, "key", None) or "?"
        msg = str(getattr(err, "msg", err)).splitlines()[0]
        raise ConfigError(f"{source}: {section}.{key}: {msg}") from None
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None


def read_params(path: str | Path = "params.yaml") -> dict:
    """The whole params file as a dict (DVC runs stages from the repository root)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found (run from the repository root, or `make params`)")
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def load_section(cls: Type[T], section: str, path: str | Path = "params.yaml") -> T:
    """Read section ``section`` of the params file into ``cls``, strictly."""
    params = read_params(path)
    if section not in params:
        raise ConfigError(f"{path}: section {section!r} is missing")
    values = params[section]
    if not isinstance(values, Mapping):
        raise ConfigError(f"{path}: section {section!r} must be a mapping, got {values!r}")
    return structured(cls, values, section, str(path))


def as_dict(cfg: Any) -> dict:
    """A config dataclass as plain data (for meta.json)."""
    return dataclasses.asdict(cfg)


@dataclass
class KeyframesConfig:
    """Key-frame selection (section ``keyframes``; the budget is the top-level ``keyframe_ratio``)."""

    selection: str = "rdp"  # rdp: turning points of the state trajectory (the paper); uniform: the ablation
    # State vector for RDP: end-effector position and gripper opening put key frames at reversals of the
    # hand's motion and at grasps/releases (what a person marks); add ee_ori / joint_states to weigh them too.
    state_keys: List[str] = field(default_factory=lambda: ["ee_pos", "gripper_states"])
    normalise_states: bool = True  # z-score each dimension with training-split statistics (units weigh alike)
    frame_multiple: int = 8  # K - 1 must be a multiple of this (CogVideoX1.5's VAE: 8); 1 = any K
    plot_episodes: int = 3  # episodes per split drawn in reports/keyframes

    def __post_init__(self) -> None:
        _check(self.selection in SELECTIONS, "keyframes.selection", self.selection, f"expected one of {SELECTIONS}")
        _check(len(self.state_keys) > 0 and len(set(self.state_keys)) == len(self.state_keys),
               "keyframes.state_keys", self.state_keys, "must be a non-empty list without repeats")
        _check(self.frame_multiple >= 1, "keyframes.frame_multiple", self.frame_multiple, "must be >= 1")
        _check(self.plot_episodes >= 0, "keyframes.plot_episodes", self.plot_episodes, "must be >= 0")


def check_keyframe_ratio(ratio: float) -> float:
    """``keyframe_ratio`` is the share of an episode's frames kept as key frames, in (0, 1]."""
    _check(isinstance(ratio, (int, float)) and not isinstance(ratio, bool) and 0.0 < ratio <= 1.0,
           "keyframe_ratio", ratio, "must be a number in (0, 1] (1.0 is the frame-to-frame baseline)")
    return float(ratio)
