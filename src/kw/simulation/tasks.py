"""Tasks, suites, arrangements and success of the physically simulated dataset (the ``simulate`` stage's robosuite
backend).

Every task lives in the one table-top scene of ``kw.simulation.scene`` (four cubes, two plates) and is one or two
steps, each "move cube A onto B" where B is a plate or another cube. **Every demo has an arrangement of its own**
(which of the 12 table slots each object stands on, plus up to ``JITTER`` of placement noise): no two demos of the
dataset share one, so no instruction tells where anything is and the world model must read the first frame.

Suites, organised like LIBERO (training on ``libero_90``, four held-out suites):

====================  ==========================================================================================
``libero_90``         training: nine goals (red/green/blue cube onto a plate or onto another cube); its first
                      demos are held in by ``prepare`` (seen goals, arrangements no training demo has)
``libero_goal``       other goals: (cube, destination) pairs no training task asks for, each part seen in training
``libero_object``     another target object (the yellow cube, never moved in training)
``libero_spatial``    training goals with the target on a slot no cube ever stands on in training
                      (``SPATIAL_SLOTS``)
``libero_10``         long-horizon: two training steps chained in one instruction ("..., then ...")
====================  ==========================================================================================

Arrangements are numbered: one seeded shuffle of every placement of the six objects on the slots with no cube on
``SPATIAL_SLOTS`` (a few hundred thousand), of which the training suite takes the first half and the other
held-out suites the second, each attempt of each demo its own number; ``libero_spatial`` numbers its own space
(target on a spatial slot). So every demo's arrangement is distinct and a pure function of (seed, suite, task,
demo, attempt).

Conventions: object names are ``<colour>_cube`` / ``<colour>_plate``; positions are ``(x, y)`` metres on the
table top in the world frame of ``sim_scene``; slots are indexed as rows of ``SLOTS``.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from kw.config import ConfigError
from kw.simulation.scene import CUBE_HALF, PLATE_COLORS, PLATE_HALF_HEIGHT, PLATE_RADIUS, TABLE_TOP, object_names

TRAIN_CUBES = ("red", "green", "blue")
NOVEL_CUBE = "yellow"
PLATES = tuple(PLATE_COLORS)
SLOTS = np.array([(x, y) for x in (-0.11, 0.0, 0.11) for y in (-0.15, -0.05, 0.05, 0.15)])  # (12, 2) metres
SPATIAL_SLOTS = (3, 8)  # two opposite corners: no cube stands there outside libero_spatial
MAX_EVAL_TASKS = 3  # held-out task files per suite: libero_goal has 3 new goals, libero_object 3
ATTEMPTS = 5  # arrangement numbers reserved per demo: one per attempt (kw.simulation.simulate.MAX_ATTEMPTS)
JITTER = 0.01  # metres of per-demo placement noise
YAW_JITTER = 0.2  # radians of per-demo cube rotation


@dataclass(frozen=True)
class Step:
    """Put object ``source`` (a cube) on ``dest`` (a plate or a cube)."""

    source: str
    dest: str

    @property
    def phrase(self) -> str:
        a, b = self.source.replace("_", " "), self.dest.replace("_", " ")
        if self.dest.endswith("_plate"):
            return f"pick up the {a} and place it on the {b}"
        return f"stack the {a} on the {b}"


@dataclass(frozen=True)
class SimTask:
    """One task file: a suite, the task's position in it (``number``: it picks the task's arrangement numbers)
    and one or more steps."""

    suite: str
    number: int
    steps: Tuple[Step, ...]

    @property
    def instruction(self) -> str:
        return ", then ".join(s.phrase for s in self.steps)

    @property
    def file_name(self) -> str:
        return f"TABLE_SCENE_{self.instruction.replace(',', '').replace(' ', '_')}_demo.hdf5"

    @property
    def objects_of_interest(self) -> List[str]:
        """Target and destination of each step, in order (LIBERO's ``obj_of_interest``)."""
        return [name for s in self.steps for name in (s.source, s.dest)]


def _goals(cubes) -> List[Step]:
    goals = []
    for a in cubes:
        goals += [Step(f"{a}_cube", f"{p}_plate") for p in PLATES]
        goals += [Step(f"{a}_cube", f"{b}_cube") for b in TRAIN_CUBES if b != a]
    return goals


def _split_goals() -> Tuple[List[Step], List[Step]]:
    """The 9 training goals and the 3 goals only ``libero_goal`` asks for."""
    goals = _goals(TRAIN_CUBES)  # 12 goals
    held_out = goals[3::4]
    return [g for g in goals if g not in held_out], held_out


def make_sim_tasks(train_tasks: int, eval_tasks: int) -> List[SimTask]:
    """The task files of all five suites; ``eval_tasks`` per held-out suite."""
    train_goals, held_out = _split_goals()
    if train_tasks > len(train_goals):
        raise ConfigError(
            f"simulate.train_tasks={train_tasks}: the robosuite backend has {len(train_goals)} "
            "training goals (each demo has its own arrangement: add demos_per_task instead)"
        )
    if eval_tasks > MAX_EVAL_TASKS:
        raise ConfigError(
            f"simulate.eval_tasks={eval_tasks}: the robosuite backend has {MAX_EVAL_TASKS} tasks per held-out suite"
        )
    tasks = [SimTask("libero_90", i, (goal,)) for i, goal in enumerate(train_goals[:train_tasks])]
    novel = [Step(f"{NOVEL_CUBE}_cube", f"{p}_plate") for p in PLATES] + [Step(f"{NOVEL_CUBE}_cube", "red_cube")]
    # libero_10 chains two training goals on four distinct objects
    chains = [
        (a, b) for a in train_goals for b in train_goals[::-1] if {a.source, a.dest}.isdisjoint({b.source, b.dest})
    ]
    for i in range(eval_tasks):
        tasks += [
            SimTask("libero_goal", i, (held_out[i % len(held_out)],)),
            SimTask("libero_object", i, (novel[i % len(novel)],)),
            SimTask("libero_spatial", i, (train_goals[(2 * i + 1) % len(train_goals)],)),
            SimTask("libero_10", i, chains[(5 * i) % len(chains)]),
        ]
    names = [(t.suite, t.file_name) for t in tasks]
    if len(set(names)) != len(names):
        raise ConfigError(f"simulate.eval_tasks={eval_tasks}: more held-out tasks than distinct goals")
    return tasks


@functools.lru_cache(maxsize=None)
def arrangement_space(target_on_spatial_slot: str = "") -> np.ndarray:
    """Every placement of the objects (``object_names()`` order) on distinct slots: ``(N, 6) int8`` slot indices.
    No cube stands on ``SPATIAL_SLOTS``, except, given ``target_on_spatial_slot`` (a cube's name), that cube,
    which always does (the spatial suite's space)."""
    names = object_names()
    cubes = [i for i, n in enumerate(names) if n.endswith("_cube")]
    rows = np.array(list(itertools.permutations(range(len(SLOTS)), len(names))), np.int8)
    on_spatial = np.isin(rows, SPATIAL_SLOTS)
    others = [i for i in cubes if names[i] != target_on_spatial_slot]
    keep = ~on_spatial[:, others].any(axis=1)
    if target_on_spatial_slot:
        keep &= on_spatial[:, names.index(target_on_spatial_slot)]
    return rows[keep]


def arrangement_number(seed: int, task: SimTask, demo: int, attempt: int, demos_per_task: int) -> int:
    """The arrangement of ``attempt`` of demo number ``demo`` of ``task``: an index into
    :func:`arrangement_space` (the task's), distinct for every (suite, task, demo, attempt) of one dataset.
    Each task owns a fixed block of its suite's numbers, so demo ``d`` stands where it stands whatever
    ``demos_per_task`` is: a dataset with more demos keeps the held-in and validation episodes of a smaller one."""
    space = len(arrangement_space(spatial_target(task)))
    half = space // 2
    if task.suite == "libero_spatial":
        base, room, tasks = 0, space, MAX_EVAL_TASKS  # a space of its own
    elif task.suite == "libero_90":
        base, room, tasks = 0, half, len(_split_goals()[0])
    else:  # the other held-out suites share the second half, a third of it each
        base, room = half + ["libero_goal", "libero_object", "libero_10"].index(task.suite) * (half // 3), half // 3
        tasks = MAX_EVAL_TASKS
    block = room // tasks
    if (demos_per_task + 1) * ATTEMPTS > block:  # +1: demo numbers have one gap (gapped_demo_numbers)
        raise ConfigError(
            f"simulate.demos_per_task={demos_per_task}: more demos than distinct arrangements "
            f"({block // ATTEMPTS - 1} per task of {task.suite})"
        )
    return int(_shuffled(seed, space)[base + task.number * block + demo * ATTEMPTS + attempt])


@functools.lru_cache(maxsize=4)
def _shuffled(seed: int, size: int) -> np.ndarray:
    return np.random.default_rng([seed, size]).permutation(size)


def spatial_target(task: SimTask) -> str:
    """The cube that ``task``'s arrangements put on a spatial slot ('' outside libero_spatial)."""
    return task.steps[0].source if task.suite == "libero_spatial" else ""


def arrangement_positions(
    task: SimTask, number: int, rng: np.random.Generator
) -> Tuple[Dict[str, np.ndarray], Dict[str, float]]:
    """Object ``(x, y)`` positions and yaws of arrangement ``number`` of ``task``'s space, plus per-demo jitter
    and cube yaws from ``rng``."""
    slots = arrangement_space(spatial_target(task))[number]
    names = object_names()
    positions = {n: SLOTS[slots[i]] + rng.uniform(-JITTER, JITTER, 2) for i, n in enumerate(names)}
    yaws = {n: float(rng.uniform(-YAW_JITTER, YAW_JITTER)) if n.endswith("_cube") else 0.0 for n in names}
    return positions, yaws


def top_height(name: str, centre_z: float) -> float:
    """Height of the top surface of object ``name`` whose centre is at ``centre_z`` metres."""
    return centre_z + (CUBE_HALF if name.endswith("_cube") else PLATE_HALF_HEIGHT)


def step_done(step: Step, positions: Dict[str, np.ndarray]) -> bool:
    """Whether ``step.source`` rests on ``step.dest`` given object centres ``(3,)`` metres."""
    src, dst = positions[step.source], positions[step.dest]
    reach = 0.8 * PLATE_RADIUS if step.dest.endswith("_plate") else 0.8 * CUBE_HALF
    on_top = abs(src[2] - CUBE_HALF - top_height(step.dest, dst[2])) < 0.01
    return bool(np.hypot(*(src[:2] - dst[:2])) < reach and on_top)


def task_done(task: SimTask, positions: Dict[str, np.ndarray]) -> bool:
    """All steps done (earlier steps must still hold) and nothing knocked off the table."""
    on_table = all(p[2] > TABLE_TOP - 0.01 for p in positions.values())
    return on_table and all(step_done(s, positions) for s in task.steps)
