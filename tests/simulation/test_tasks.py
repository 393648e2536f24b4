"""Suites, instructions, arrangements and the success judge of the simulated dataset (no simulator needed)."""

import numpy as np
import pytest

from kw.config import ConfigError
from kw.simulation.scene import CUBE_HALF, PLATE_HALF_HEIGHT, TABLE_TOP, object_names
from kw.simulation.tasks import (
    ATTEMPTS,
    MAX_EVAL_TASKS,
    SLOTS,
    SPATIAL_SLOTS,
    Step,
    SimTask,
    arrangement_number,
    arrangement_positions,
    arrangement_space,
    make_sim_tasks,
    spatial_target,
    step_done,
    task_done,
)


def test_suites_are_organised_like_libero():
    tasks = make_sim_tasks(9, 2)
    by_suite = {s: [t for t in tasks if t.suite == s] for s in {t.suite for t in tasks}}
    assert {s: len(v) for s, v in by_suite.items()} == {
        "libero_90": 9,
        "libero_goal": 2,
        "libero_object": 2,
        "libero_spatial": 2,
        "libero_10": 2,
    }
    train = by_suite["libero_90"]
    train_goals = {t.steps for t in train}
    # goal: (cube, destination) pairs no training task asks for, each part of them seen in training
    parts = {name for t in train for name in t.objects_of_interest}
    assert all(t.steps not in train_goals and set(t.objects_of_interest) <= parts for t in by_suite["libero_goal"])
    # object: a target never moved in training
    moved = {s.source for t in train for s in t.steps}
    assert all(t.steps[0].source not in moved for t in by_suite["libero_object"])
    # spatial: training goals, with the target on a slot no cube stands on in training
    assert all(t.steps in train_goals for t in by_suite["libero_spatial"])
    # 10: two training steps on four distinct objects
    for t in by_suite["libero_10"]:
        assert len(t.steps) == 2 and len(set(t.objects_of_interest)) == 4 and ", then " in t.instruction
        assert all((step,) in train_goals for step in t.steps)


def test_instructions_name_target_and_destination():
    task = SimTask("libero_90", 0, (Step("red_cube", "pink_plate"),))
    assert task.instruction == "pick up the red cube and place it on the pink plate"
    assert task.file_name == "TABLE_SCENE_pick_up_the_red_cube_and_place_it_on_the_pink_plate_demo.hdf5"
    assert SimTask("x", 1, (Step("blue_cube", "red_cube"),)).instruction == "stack the blue cube on the red cube"
    assert task.objects_of_interest == ["red_cube", "pink_plate"]


def test_task_files_are_distinct_up_to_the_limits():
    tasks = make_sim_tasks(9, MAX_EVAL_TASKS)
    assert len({(t.suite, t.file_name) for t in tasks}) == len(tasks) == 9 + 4 * MAX_EVAL_TASKS
    with pytest.raises(ConfigError, match="simulate.train_tasks=10"):
        make_sim_tasks(10, 1)
    with pytest.raises(ConfigError, match="simulate.eval_tasks=10"):
        make_sim_tasks(1, 10)


def _slots(task, number):
    return tuple(arrangement_space(spatial_target(task))[number])


def test_every_demo_of_the_dataset_has_an_arrangement_of_its_own():
    """Each attempt of each demo gets its own number; no two (suite, task, demo, attempt) share an arrangement,
    across suites either, so no seen-task or held-out episode stands as a training demo did."""
    demos, seen = 24, {}
    for task in make_sim_tasks(9, MAX_EVAL_TASKS):
        count = demos if task.suite == "libero_90" else 20
        for demo in range(count + 1):
            for attempt in range(ATTEMPTS):
                slots = _slots(task, arrangement_number(0, task, demo, attempt, count))
                assert slots not in seen, (task, demo, attempt, seen.get(slots))
                seen[slots] = (task.suite, task.number, demo, attempt)
    assert len(seen) == (9 * 25 + 4 * MAX_EVAL_TASKS * 21) * ATTEMPTS
    task = make_sim_tasks(1, 1)[0]
    assert arrangement_number(0, task, 3, 0, 24) != arrangement_number(1, task, 3, 0, 24)  # the seed reshuffles
    with pytest.raises(ConfigError, match="simulate.demos_per_task=100000"):
        arrangement_number(0, task, 0, 0, 100000)


def test_a_demo_stands_where_it_stands_whatever_the_number_of_demos():
    """More demos per task add arrangements and keep the earlier ones: the held-in and validation demos (the first
    ones) of a 24-demo dataset are those of a 96-demo one, so a data-size experiment is judged on the same episodes."""
    for task in make_sim_tasks(9, MAX_EVAL_TASKS):
        for demo in (0, 3, 5, 23):
            numbers = {arrangement_number(0, task, demo, attempt, count) for count in (24, 48, 96) for attempt in (0,)}
            assert len(numbers) == 1, (task, demo, numbers)


def test_only_the_spatial_suite_puts_a_cube_on_a_spatial_slot():
    names = object_names()
    cubes = [i for i, n in enumerate(names) if n.endswith("_cube")]
    assert not np.isin(arrangement_space()[:, cubes], SPATIAL_SLOTS).any()
    spatial = arrangement_space("red_cube")
    assert np.isin(spatial[:, names.index("red_cube")], SPATIAL_SLOTS).all()
    others = [i for i in cubes if names[i] != "red_cube"]
    assert not np.isin(spatial[:, others], SPATIAL_SLOTS).any()
    # every slot a plate can use in training, and every non-spatial slot some cube stands on
    assert set(np.unique(arrangement_space()[:, cubes])) == set(range(len(SLOTS))) - set(SPATIAL_SLOTS)


def test_arrangements_are_seeded_and_jittered_slots():
    task = SimTask("libero_90", 0, (Step("red_cube", "pink_plate"),))
    a, yaw_a = arrangement_positions(task, 1234, np.random.default_rng(1))
    b, _ = arrangement_positions(task, 1234, np.random.default_rng(1))
    c, _ = arrangement_positions(task, 1234, np.random.default_rng(2))
    assert all(np.array_equal(a[n], b[n]) for n in a) and not all(np.array_equal(a[n], c[n]) for n in a)
    assert set(a) == set(object_names())
    slots = arrangement_space()[1234]
    for i, name in enumerate(object_names()):  # each object within the jitter of its slot
        assert np.abs(a[name] - SLOTS[slots[i]]).max() <= 0.01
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
