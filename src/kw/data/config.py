"""Configs of the data stages: ``simulate`` (the embedded LIBERO-schema source) and ``prepare``
(LIBERO demos -> fixed-length episodes). Read with :func:`kw.config.load_section`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.data.libero import IMAGE_KEYS


LIBERO_SUITES = ("libero_90", "libero_10", "libero_goal", "libero_object", "libero_spatial")


FLIP_MODES = ("rot180", "vflip", "none")


BAD_EPISODE_POLICIES = ("raise", "skip")


SIM_BACKENDS = ("robosuite", "procedural")


CAMERA_KEYS = IMAGE_KEYS  # LIBERO's image observations (obs/<key>)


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
    # robosuite: the cameras rendered and stored (LIBERO has both; prepare reads one, ``prepare.camera``). Each
    # costs about a third of the simulation time; the frames of one do not depend on whether the other is rendered.
    cameras: List[str] = field(default_factory=lambda: list(CAMERA_KEYS))

    def __post_init__(self) -> None:
        check(self.backend in SIM_BACKENDS, "simulate.backend", self.backend, f"expected one of {SIM_BACKENDS}")
        for name in ("train_tasks", "eval_tasks", "demos_per_task", "eval_demos_per_task", "workers"):
            check(getattr(self, name) >= 1, f"simulate.{name}", getattr(self, name), "must be >= 1")
        check(self.image_size >= 32, "simulate.image_size", self.image_size, "must be >= 32")
        check(len(self.cameras) >= 1 and len(set(self.cameras)) == len(self.cameras)
              and set(self.cameras) <= set(CAMERA_KEYS), "simulate.cameras", self.cameras,
              f"expected one or both of {list(CAMERA_KEYS)}")
        check(40 <= self.min_steps <= self.max_steps, "simulate.min_steps", self.min_steps,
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
        check(self.frames >= 2, "prepare.frames", self.frames, "must be >= 2")
        check(self.fps >= 1, "prepare.fps", self.fps, "must be >= 1")
        for name in ("height", "width"):
            v = getattr(self, name)
            check(v >= 16 and v % 16 == 0, f"prepare.{name}", v,
                   "must be a positive multiple of 16 (the video VAE downsamples by 8 and patches by 2)")
        check(self.camera in CAMERA_KEYS, "prepare.camera", self.camera,
               "expected agentview_rgb or eye_in_hand_rgb")
        check(self.flip in FLIP_MODES, "prepare.flip", self.flip, f"expected one of {FLIP_MODES}")
        check(0.0 <= self.noop_threshold < 1.0, "prepare.noop_threshold", self.noop_threshold,
               "must be in [0, 1)")
        check(self.min_steps >= self.frames, "prepare.min_steps", self.min_steps,
               f"must be >= prepare.frames ({self.frames}) so that no frame is repeated")
        check(len(self.train_suites) > 0, "prepare.train_suites", self.train_suites, "must not be empty")
        overlap = set(self.train_suites) & set(self.eval_suites)
        check(not overlap, "prepare.eval_suites", self.eval_suites, f"overlaps train_suites in {sorted(overlap)}")
        check(self.on_bad_episode in BAD_EPISODE_POLICIES, "prepare.on_bad_episode", self.on_bad_episode,
               f"expected one of {BAD_EPISODE_POLICIES}")
        check(0 <= self.compression <= 9, "prepare.compression", self.compression, "gzip level must be 0..9")
