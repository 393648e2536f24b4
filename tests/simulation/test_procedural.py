import hashlib

import numpy as np
import pytest

from kw.simulation import procedural
from kw.simulation.config import SimulateConfig
from kw.data.episodes import noop_keep_mask
from kw.readers.libero import iter_suites, iter_task_episodes
from kw.errors import InputError


def test_tasks_cover_the_five_suites_with_language():
    tasks = procedural.make_tasks(SimulateConfig(train_tasks=4, eval_tasks=1))
    assert sorted({t.suite for t in tasks}) == [
        "libero_10",
        "libero_90",
        "libero_goal",
        "libero_object",
        "libero_spatial",
    ]
    assert len({t.file_name for t in tasks}) == len(tasks)
    train = {(t.layout_seed, t.target, t.plate, t.then) for t in tasks if t.suite == "libero_90"}
    held_out = [t for t in tasks if t.suite != "libero_90"]
    assert not any((t.layout_seed, t.target, t.plate, t.then) in train for t in held_out)
    assert {t.layout_seed for t in tasks if t.suite == "libero_spatial"}.isdisjoint({s for s, *_ in train})
    assert {t.target for t in tasks if t.suite == "libero_object"}.isdisjoint({t for _, t, *_ in train})
    assert all(t.file_name.endswith("_demo.hdf5") for t in tasks)


def test_demos_have_noops_and_move_the_target(procedural_root):
    suite, path = next(iter_suites(procedural_root, ["libero_90"]))
    ep = next(iter_task_episodes(path, suite))
    keep = noop_keep_mask(ep.actions)
    assert not keep[0] and 0 < (~keep).sum() < 30  # idle start and gripper holds are no-ops
    z = ep.states["ee_pos"][:, 2]
    assert z.min() < 0.03 and z.max() > 0.14  # descends to grasp and lifts
    gripper = ep.actions[:, 6]
    assert set(np.unique(gripper)) == {-1.0, 1.0}
    upright = ep.frames[:, ::-1, ::-1]
    assert upright[:, :8].mean() < upright[:, -8:].mean()  # dark wall at the top, table below, once upright


def test_same_seed_same_bytes(tmp_path):
    cfg = SimulateConfig(
        train_tasks=1, eval_tasks=1, demos_per_task=1, eval_demos_per_task=1, image_size=32, min_steps=60, max_steps=60
    )
    digests = []
    for name in ("a", "b"):
        procedural.generate(tmp_path / name, cfg)
        digests.append(
            {
                p.relative_to(tmp_path / name).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted((tmp_path / name).rglob("*.hdf5"))
            }
        )
    assert digests[0] == digests[1] and len(digests[0]) == 5


def test_many_tasks_get_distinct_files_and_the_first_twelve_keep_their_layouts():
    from kw.simulation.procedural import make_tasks

    tasks = make_tasks(SimulateConfig(backend="procedural", train_tasks=200, eval_tasks=50))
    assert len({(t.suite, t.file_name) for t in tasks}) == len(tasks) == 200 + 4 * 50
    assert [t.layout_seed for t in tasks[:12]] == [0, 1, 2] * 4
    with pytest.raises(InputError, match="simulate.train_tasks=400"):
        make_tasks(SimulateConfig(backend="procedural", train_tasks=400))
