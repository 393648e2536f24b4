"""The scripted waypoint policy against an ideal point robot (no simulator needed)."""

import numpy as np

from kw.simulation.policy import ACTION_SCALE, CLOSE, OPEN, ScriptedPolicy, plan
from kw.simulation.scene import CUBE_HALF, TABLE_TOP
from kw.simulation.tasks import SimTask, Step, top_height


def _run(task, objects, seed=0, lag=0.5):
    """Move a point end effector by ``lag`` x the commanded delta; carry the cube while the gripper is closed."""
    rng = np.random.default_rng(seed)
    ee = np.array([-0.1, 0.0, 1.0])
    policy = ScriptedPolicy(plan(task, ee.copy(), rng), speed=0.8)
    actions, held = [], None
    for _ in range(2000):
        action = policy.act(ee, objects)
        if action is None:
            return np.array(actions), objects
        actions.append(action)
        ee = ee + lag * ACTION_SCALE * action[:3]
        if action[6] == CLOSE and held is None:
            held = min((n for n in objects if n.endswith("_cube")), key=lambda n: np.linalg.norm(objects[n] - ee))
        if action[6] == OPEN and held is not None:  # release: drop onto whatever is below
            below = [n for n in objects if n != held and np.hypot(*(objects[n][:2] - ee[:2])) < 0.04]
            floor = max([top_height(n, objects[n][2]) for n in below], default=TABLE_TOP)
            objects[held] = np.array([ee[0], ee[1], floor + CUBE_HALF])
            held = None
        if held is not None:
            objects[held] = ee.copy()
    raise AssertionError("policy did not finish")


def test_pick_and_place_reaches_the_destination_with_one_grasp_and_one_release():
    objects = {
        "red_cube": np.array([0.1, -0.1, TABLE_TOP + CUBE_HALF]),
        "pink_plate": np.array([-0.05, 0.1, TABLE_TOP + 0.006]),
    }
    task = SimTask("libero_90", 0, (Step("red_cube", "pink_plate"),))
    actions, final = _run(task, dict(objects))
    grip = actions[:, 6]
    assert list(np.unique(grip)) == [OPEN, CLOSE]
    assert (np.diff(grip) != 0).sum() == 2  # close once, open once
    assert np.hypot(*(final["red_cube"][:2] - objects["pink_plate"][:2])) < 0.01
    assert np.abs(actions[:, :3]).max() <= 1.0 and not actions[:, 3:6].any()


def test_idle_steps_are_exact_noops_and_timing_depends_on_the_seed():
    objects = {
        "red_cube": np.array([0.1, -0.1, TABLE_TOP + CUBE_HALF]),
        "blue_cube": np.array([0.0, 0.1, TABLE_TOP + CUBE_HALF]),
    }
    task = SimTask("libero_90", 0, (Step("red_cube", "blue_cube"),))
    a, _ = _run(task, dict(objects), seed=0)
    b, _ = _run(task, dict(objects), seed=0)
    c, _ = _run(task, dict(objects), seed=5)
    assert np.array_equal(a, b) and (len(a) != len(c) or not np.array_equal(a, c))
    first_move = np.argmax(np.abs(a[:, :3]).sum(axis=1) > 0)
    assert 2 <= first_move <= 7 and not a[:first_move, :6].any()
