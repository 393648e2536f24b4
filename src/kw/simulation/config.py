"""Config of the ``simulate`` stage (section ``simulate``): the embedded source of LIBERO-schema demos."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check
from kw.readers.libero import IMAGE_KEYS

SIM_BACKENDS = ("robosuite", "procedural")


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
    cameras: List[str] = field(default_factory=lambda: list(IMAGE_KEYS))
    # robosuite: the share of triangles kept in the robot's visual meshes (1 = robosuite's). The CPU renderer's
    # cost is mostly these triangles; a fifth of them renders a frame about 3x faster, 28-29 dB PSNR from the full
    # meshes' frames at 128 px (the arm's shading). Physics is untouched.
    mesh_detail: float = 0.2

    def __post_init__(self) -> None:
        check(self.backend in SIM_BACKENDS, "simulate.backend", self.backend, f"expected one of {SIM_BACKENDS}")
        for name in ("train_tasks", "eval_tasks", "demos_per_task", "eval_demos_per_task", "workers"):
            check(getattr(self, name) >= 1, f"simulate.{name}", getattr(self, name), "must be >= 1")
        check(self.image_size >= 32, "simulate.image_size", self.image_size, "must be >= 32")
        check(
            len(self.cameras) >= 1
            and len(set(self.cameras)) == len(self.cameras)
            and set(self.cameras) <= set(IMAGE_KEYS),
            "simulate.cameras",
            self.cameras,
            f"expected one or both of {list(IMAGE_KEYS)}",
        )
        check(0 < self.mesh_detail <= 1, "simulate.mesh_detail", self.mesh_detail, "must be in (0, 1]")
        check(
            40 <= self.min_steps <= self.max_steps,
            "simulate.min_steps",
            self.min_steps,
            f"must satisfy 40 <= min_steps <= max_steps ({self.max_steps})",
        )
