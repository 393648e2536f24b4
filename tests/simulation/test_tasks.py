"""Suites, instructions, layouts and the success judge of the simulated dataset (no simulator needed)."""

import numpy as np
import pytest

from kw.config import ConfigError
from kw.simulation.scene import CUBE_HALF, PLATE_HALF_HEIGHT, TABLE_TOP, object_names
from kw.simulation.tasks import (MAX_EVAL_TASKS, SLOTS, Step, SimTask, layout_positions, make_sim_tasks,
                               step_done, task_done)


def test_suites_are_organised_like_libero():
    tasks = make_sim_tasks(9, 2)
    by_suite = {s: [t for t in tasks if t.suite == s] for s in {t.suite for t in tasks}}
    assert {s: len(v) for s, v in by_suite.items()} == {"libero_90": 9, "libero_goal": 2, "libero_object": 2,
                                                         "libero_spatial": 2, "libero_10": 2}
    train = by_suite["libero_90"]
    train_goals = {t.steps for t in train}
    train_layouts = {t.layout for t in train}
    # goal: same scenes, goals no training task asks for
    assert all(t.layout in train_layouts and t.steps not in train_goals for t in by_suite["libero_goal"])
    # object: a target never moved in training
    moved = {s.source for t in train for s in t.steps}
    assert all(t.steps[0].source not in moved for t in by_suite["libero_object"])
    # spatial: unseen layouts
    assert all(t.layout not in train_layouts for t in by_suite["libero_spatial"])
    # 10: two steps on four distinct objects
    for t in by_suite["libero_10"]:
        assert len(t.steps) == 2 and len(set(t.objects_of_interest)) == 4 and ", then " in t.instruction


def test_instructions_name_target_and_destination():
    task = SimTask("libero_90", 0, (Step("red_cube", "pink_plate"),))
    assert task.instruction == "pick up the red cube and place it on the pink plate"
    assert task.file_name == "TABLE_SCENE0_pick_up_the_red_cube_and_place_it_on_the_pink_plate_demo.hdf5"
    assert SimTask("x", 1, (Step("blue_cube", "red_cube"),)).instruction == "stack the blue cube on the red cube"
    assert task.objects_of_interest == ["red_cube", "pink_plate"]


def test_task_files_are_distinct_up_to_the_limits():
    tasks = make_sim_tasks(27, MAX_EVAL_TASKS)
    assert len({(t.suite, t.file_name) for t in tasks}) == len(tasks) == 27 + 4 * MAX_EVAL_TASKS
    with pytest.raises(ConfigError, match="simulate.train_tasks=28"):
        make_sim_tasks(28, 1)
    with pytest.raises(ConfigError, match="simulate.eval_tasks=10"):
        make_sim_tasks(1, 10)


def test_layouts_are_seeded_and_jittered_slots():
    a, yaw_a = layout_positions(3, np.random.default_rng(1))
    b, _ = layout_positions(3, np.random.default_rng(1))
    c, _ = layout_positions(3, np.random.default_rng(2))
    assert all(np.array_equal(a[n], b[n]) for n in a) and not all(np.array_equal(a[n], c[n]) for n in a)
    assert set(a) == set(object_names())
    nearest = [np.abs(SLOTS - a[n]).max(axis=1).min() for n in a]
    assert max(nearest) <= 0.01
    xy = np.array(list(a.values()))
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)[np.triu_indices(len(xy), 1)]
    assert gaps.min() > 0.07  # a plate (radius 5 cm) never overlaps a cube (half-size 2 cm)
    assert all(yaw_a[n] == 0.0 for n in a if n.endswith("_plate"))


def _resting(name_xy: dict) -> dict:
    out = {}
    for name, (x, y, on) in name_xy.items():
        base = TABLE_TOP if on is None else out[on][2] + (CUBE_HALF if on.endswith("_cube") else PLATE_HALF_HEIGHT)
        half = CUBE_HALF if name.endswith("_cube") else PLATE_HALF_HEIGHT
        out[name] = np.array([x, y, base + half])
    return out


def test_success_judge_on_constructed_scenes():
    place = Step("red_cube", "pink_plate")
    on_plate = _resting({"pink_plate": (0.1, 0.1, None), "red_cube": (0.11, 0.1, "pink_plate")})
    beside = _resting({"pink_plate": (0.1, 0.1, None), "red_cube": (0.2, 0.1, None)})
    held_above = {**on_plate, "red_cube": on_plate["red_cube"] + [0, 0, 0.05]}
    assert step_done(place, on_plate) and not step_done(place, beside) and not step_done(place, held_above)
    stack = Step("blue_cube", "red_cube")
    stacked = _resting({"red_cube": (0.0, 0.0, None), "blue_cube": (0.005, 0.0, "red_cube")})
    assert step_done(stack, stacked) and not step_done(Step("red_cube", "blue_cube"), stacked)
    fallen = {**stacked, "blue_cube": np.array([0.3, 0.0, TABLE_TOP - 0.2])}
    assert not task_done(SimTask("x", 0, (Step("red_cube", "red_cube"),)), fallen)
