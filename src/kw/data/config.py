"""Configs of ``data`` (where the demonstrations come from) and ``prepare`` (LIBERO demos -> fixed-length
episodes); ``simulate``'s is :mod:`kw.simulation.config`, the LeRobot column mapping :mod:`kw.readers.lerobot_keys`.
Read with :func:`kw.config.load_section`.

``data.source`` switches the DAG between the two sources with one override. ``dvc.yaml`` reads two keys derived
from it by OmegaConf resolvers registered here (so both ``kw params`` and ``dvc exp run``'s hydra composition
compute them; they are never set by hand):

- ``data.raw_root``: the folder ``prepare`` and ``evaluate`` read, ``data/raw`` (simulate's output),
  ``data.libero_root`` or ``data.lerobot_root``. An absolute path outside the repository is a DVC *external
  dependency*: DVC hashes its files in place (no copy into the cache, unlike ``dvc import-url``) and a changed
  file makes ``prepare`` out of date at the next ``dvc status``, with no ``dvc update`` step (which an import
  would need).
- ``data.simulate_stages``: what ``dvc.yaml``'s ``simulate`` ``foreach`` iterates, ``{raw: data/raw}`` (one stage,
  ``simulate@raw``) or ``{}`` (no simulate stage at all: DVC has no conditional stages, and a frozen one would
  still demand its outputs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List

from omegaconf import OmegaConf

from kw.config import ConfigError, check
from kw.readers.lerobot_keys import LerobotKeys
from kw.readers.libero import IMAGE_KEYS

FLIP_MODES = ("rot180", "vflip", "none")
BAD_EPISODE_POLICIES = ("raise", "skip")
DATA_SOURCES = ("simulate", "libero", "lerobot")
SIMULATED_RAW = "data/raw"  # the simulate stage's output (dvc.yaml)


def raw_root(source: str, libero_root: str, lerobot_root: str = "") -> str:
    """The folder ``prepare`` reads for ``data.source``; a bad source or root raises ConfigError."""
    if source not in DATA_SOURCES:
        raise ConfigError(f"data.source={source!r}: expected one of {DATA_SOURCES}")
    if source == "simulate":
        return SIMULATED_RAW
    key, root, what = (
        ("data.libero_root", libero_root, "LIBERO's datasets folder")
        if source == "libero"
        else ("data.lerobot_root", lerobot_root, "the folder holding one LeRobot dataset per suite")
    )
    if not root or not Path(root).is_absolute():
        raise ConfigError(
            f"{key}={root!r}: data.source={source} needs the absolute path of {what} (libero_90/, libero_10/, ...)"
        )
    if not Path(root).is_dir():
        raise ConfigError(f"{key}={root!r}: no such folder")
    return str(root)


def simulate_stages(source: str) -> Dict[str, str]:
    """What dvc.yaml's ``simulate`` foreach builds: one stage writing ``data/raw``, or none."""
    return {"raw": SIMULATED_RAW} if source == "simulate" else {}


for _name, _fn in (("kw.raw_root", raw_root), ("kw.simulate_stages", simulate_stages)):
    if not OmegaConf.has_resolver(_name):
        OmegaConf.register_new_resolver(_name, _fn)


def _unresolved(value) -> bool:
    return isinstance(value, str) and value.startswith("${")


def raw_format(source: str) -> str:
    """The file format under ``data.raw_root``: ``libero`` (HDF5 task files: simulate's and LIBERO's) or ``lerobot``."""
    return "lerobot" if source == "lerobot" else "libero"


@dataclass
class DataConfig:
    """Where the demonstrations come from (section ``data``; read by dvc.yaml's templating and by ``prepare``)."""

    source: str = "simulate"  # simulate: the embedded source (stage simulate); libero: a downloaded LIBERO
    libero_root: str = ""  # absolute path of LIBERO's datasets folder (libero_90/, libero_10/, ...); source=libero
    lerobot_root: str = ""  # absolute path of a folder with one LeRobot dataset per suite; source=lerobot
    lerobot: LerobotKeys = field(default_factory=LerobotKeys)
    # Derived from the roots above when params are composed (see the module docstring); never set by hand.
    raw_root: str = "${kw.raw_root:${.source},${.libero_root},${.lerobot_root}}"
    simulate_stages: Dict[str, str] = "${kw.simulate_stages:${.source}}"  # type: ignore[assignment]

    def __post_init__(self) -> None:
        expected = raw_root(self.source, self.libero_root, self.lerobot_root)  # checks source and root
        # Left as interpolations when the schema is built (hydra resolves them after the overrides); checked once
        # resolved, so that a hand-set value cannot disagree with the source.
        derived = "is derived from data.source and its root: set those instead"
        if not _unresolved(self.raw_root):
            check(self.raw_root == expected, "data.raw_root", self.raw_root, derived)
        if not _unresolved(self.simulate_stages):
            check(
                dict(self.simulate_stages) == simulate_stages(self.source),
                "data.simulate_stages",
                self.simulate_stages,
                derived,
            )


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
    eval_suites: List[str] = field(
        default_factory=lambda: ["libero_10", "libero_goal", "libero_object", "libero_spatial"]
    )
    # The first heldin_demos demos of each training task (file order) go to eval.h5 as suite <suite>_heldin instead
    # of train.h5: the same goals in new arrangements, scored apart from the held-out suites.
    heldin_demos: int = 0
    # The next validation_demos demos of each training task go to eval.h5 as suite <suite>_val: training goals in
    # new arrangements on which designs are chosen (dvc exp show), so that no reported suite chose anything.
    validation_demos: int = 0
    on_bad_episode: str = "raise"  # raise: stop with the file/demo/key; skip: count it in meta.json
    compression: int = 4  # gzip level of the prepared HDF5 frames
    # Longest a read of one task file's header or one demo may take (a corrupt file can hang libhdf5): past it
    # the file is an error (or, with on_bad_episode=skip, skipped). Reads take well under a second.
    read_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        check(self.frames >= 2, "prepare.frames", self.frames, "must be >= 2")
        check(self.fps >= 1, "prepare.fps", self.fps, "must be >= 1")
        for name in ("height", "width"):
            v = getattr(self, name)
            check(
                v >= 16 and v % 16 == 0,
                f"prepare.{name}",
                v,
                "must be a positive multiple of 16 (the video VAE downsamples by 8 and patches by 2)",
            )
        check(self.camera in IMAGE_KEYS, "prepare.camera", self.camera, "expected agentview_rgb or eye_in_hand_rgb")
        check(self.flip in FLIP_MODES, "prepare.flip", self.flip, f"expected one of {FLIP_MODES}")
        check(0.0 <= self.noop_threshold < 1.0, "prepare.noop_threshold", self.noop_threshold, "must be in [0, 1)")
        check(
            self.min_steps >= self.frames,
            "prepare.min_steps",
            self.min_steps,
            f"must be >= prepare.frames ({self.frames}) so that no frame is repeated",
        )
        check(len(self.train_suites) > 0, "prepare.train_suites", self.train_suites, "must not be empty")
        for name in ("train_suites", "eval_suites"):  # a suite named twice would be prepared twice
            suites = list(getattr(self, name))
            twice = sorted({s for s in suites if suites.count(s) > 1})
            check(not twice, f"prepare.{name}", suites, f"names {twice} more than once")
        overlap = set(self.train_suites) & set(self.eval_suites)
        check(not overlap, "prepare.eval_suites", self.eval_suites, f"overlaps train_suites in {sorted(overlap)}")
        check(self.heldin_demos >= 0, "prepare.heldin_demos", self.heldin_demos, "must be >= 0")
        check(self.validation_demos >= 0, "prepare.validation_demos", self.validation_demos, "must be >= 0")
        named = sorted(s for s in list(self.train_suites) + list(self.eval_suites) if s.endswith(("_heldin", "_val")))
        check(
            not named,
            "prepare.eval_suites",
            named,
            "names ending in _heldin or _val are made by prepare.heldin_demos and prepare.validation_demos",
        )
        check(
            self.on_bad_episode in BAD_EPISODE_POLICIES,
            "prepare.on_bad_episode",
            self.on_bad_episode,
            f"expected one of {BAD_EPISODE_POLICIES}",
        )
        check(0 <= self.compression <= 9, "prepare.compression", self.compression, "gzip level must be 0..9")
        check(self.read_timeout_s > 0, "prepare.read_timeout_s", self.read_timeout_s, "must be > 0")
