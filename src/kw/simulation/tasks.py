"""Tasks, suites and success of the physically simulated dataset (the ``simulate`` stage's robosuite backend).

Every task lives in the one table-top scene of ``kw.simulation.scene`` (four cubes, two plates) and is a layout
number plus one or two steps, each "move cube A onto B" where B is a plate or another cube. The instruction names
the target and the destination among several candidates, so text conditioning decides which object moves.

Suites, organised like LIBERO (training on ``libero_90``, four held-out suites):

====================  ==========================================================================================
``libero_90``         training: layouts 0-2, nine goals (red/green/blue cube onto a plate or onto another cube)
``libero_goal``       same scenes as training, other goals (three goals no training task asks for)
``libero_object``     same scenes, another target object (the yellow cube, never moved in training)
``libero_spatial``    training goals in unseen layouts (object arrangements 100, 101, ...)
``libero_10``         long-horizon: two training steps chained in one instruction ("..., then ...")
====================  ==========================================================================================

Conventions: object names are ``<colour>_cube`` / ``<colour>_plate``; positions are ``(x, y)`` metres on the
table top in the world frame of ``sim_scene``; a layout is a pure function of its number (no global RNG).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from kw.config import ConfigError
from kw.simulation.scene import CUBE_HALF, PLATE_COLORS, PLATE_HALF_HEIGHT, PLATE_RADIUS, TABLE_TOP, object_names

TRAIN_CUBES = ("red", "green", "blue")
NOVEL_CUBE = "yellow"
PLATES = tuple(PLATE_COLORS)
TRAIN_LAYOUTS = (0, 1, 2)
SLOTS = np.array([(x, y) for x in (-0.11, 0.0, 0.11) for y in (-0.15, -0.05, 0.05, 0.15)])
MAX_EVAL_TASKS = 9  # 3 layouts x 3 held-out goals (libero_goal) or 3 novel-object goals (libero_object)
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
    """One task file: a suite, a layout number and one or more steps."""

    suite: str
    layout: int
    steps: Tuple[Step, ...]

    @property
    def instruction(self) -> str:
        return ", then ".join(s.phrase for s in self.steps)

    @property
    def file_name(self) -> str:
        return f"TABLE_SCENE{self.layout}_{self.instruction.replace(',', '').replace(' ', '_')}_demo.hdf5"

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


def _interleave(layouts, goals) -> List[Tuple[int, Step]]:
    """(layout, goal) pairs ordered so that any prefix covers layouts and goals evenly."""
    return [(layouts[i % len(layouts)], goals[(i + i // len(layouts)) % len(goals)])
            for i in range(len(layouts) * len(goals))]


def make_sim_tasks(train_tasks: int, eval_tasks: int) -> List[SimTask]:
    """The task files of all five suites; ``eval_tasks`` per held-out suite."""
    goals = _goals(TRAIN_CUBES)  # 12 goals
    held_out = goals[3::4]  # 3 goals only libero_goal asks for
    train_goals = [g for g in goals if g not in held_out]
    train = _interleave(TRAIN_LAYOUTS, train_goals)
    if train_tasks > len(train):
        raise ConfigError(f"simulate.train_tasks={train_tasks}: the robosuite backend has {len(train)} training tasks")
    if eval_tasks > MAX_EVAL_TASKS:
        raise ConfigError(f"simulate.eval_tasks={eval_tasks}: the robosuite backend has {MAX_EVAL_TASKS} "
                          "tasks per held-out suite")
    tasks = [SimTask("libero_90", layout, (goal,)) for layout, goal in train[:train_tasks]]
    novel = [Step(f"{NOVEL_CUBE}_cube", f"{p}_plate") for p in PLATES] + [Step(f"{NOVEL_CUBE}_cube", "red_cube")]
    for i in range(eval_tasks):
        layout, turn = TRAIN_LAYOUTS[i % len(TRAIN_LAYOUTS)], i // len(TRAIN_LAYOUTS)
        first = train_goals[(i + turn) % len(train_goals)]
        second = next(g for g in train_goals[::-1] if {g.source, g.dest}.isdisjoint({first.source, first.dest}))
        tasks += [SimTask("libero_goal", layout, (held_out[(i + turn) % len(held_out)],)),
                  SimTask("libero_object", layout, (novel[(i + turn) % len(novel)],)),
                  SimTask("libero_spatial", 100 + i, (train_goals[(2 * i + 1) % len(train_goals)],)),
                  SimTask("libero_10", layout, (first, second))]
    names = [(t.suite, t.file_name) for t in tasks]
    assert len(set(names)) == len(names), "task files must be distinct"
    return tasks


def layout_positions(layout: int, rng: np.random.Generator) -> Tuple[Dict[str, np.ndarray], Dict[str, float]]:
    """Object ``(x, y)`` positions and yaws: fixed slots per ``layout`` plus per-demo jitter from ``rng``."""
    order = np.random.default_rng(layout).permutation(len(SLOTS))
    names = object_names()
    positions = {n: SLOTS[order[i]] + rng.uniform(-JITTER, JITTER, 2) for i, n in enumerate(names)}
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
