"""The robosuite backend for real: the `simulate` stage renders one short demo per task of every kind (place,
stack, held-out suites, two-step), in worker processes, then the files go through the unchanged LIBERO reader and
prepare. Rendering must work here: a missing GL backend fails these tests, it does not skip them."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
import yaml

from conftest import REPO
from kw.data.cameras import project
from kw.data.config import PrepareConfig
from kw.readers.libero import LIBERO_SUITES
from kw.readers.libero import IMAGE_KEYS, iter_suites, iter_task_episodes
from kw.data.prepare import prepare_dataset
from kw.data.prepared_split import PreparedDataset
from kw.simulation.scene import CUBE_COLORS, object_names
from kw.simulation.simulate import frame_is_sane
from kw.io import read_json

SIM = dict(
    backend="robosuite",
    seed=3,
    train_tasks=3,
    eval_tasks=1,
    demos_per_task=1,
    eval_demos_per_task=1,
    image_size=64,
    min_steps=90,
    max_steps=400,
    workers=2,
)
ENV = {**os.environ, "MUJOCO_GL": "egl"}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    (root / "params.yaml").write_text(yaml.safe_dump({"simulate": SIM}))
    done = subprocess.run(
        [sys.executable, str(REPO / "stages" / "simulate.py"), "raw", "sheets", "sim.json"],
        cwd=root,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return root


def test_every_task_succeeds_and_is_recorded(simulated):
    meta = read_json(simulated / "raw" / "meta.json")
    assert len(meta["tasks"]) == 3 + 4 and meta["episodes"] == 7
    assert all(t["demos"] == 1 and 0 < t["success_rate"] <= 1 for t in meta["tasks"])
    metrics = read_json(simulated / "sim.json")
    assert metrics["simulate_episodes"] == 7 and metrics["simulate_episodes_per_minute"] > 0
    sheets = sorted((simulated / "sheets").rglob("*.png"))
    assert len(sheets) == 7


def test_files_pass_the_libero_reader_with_evaluation_extras(simulated):
    files = list(iter_suites(simulated / "raw", LIBERO_SUITES))
    assert {suite for suite, _ in files} == set(LIBERO_SUITES)
    for suite, path in files:
        (ep,) = list(iter_task_episodes(path, suite))
        assert ep.num_steps >= SIM["min_steps"] and ep.frames.shape[1:] == (64, 64, 3)
        assert all(frame_is_sane(f) for f in ep.frames)
        with h5py.File(path) as f:
            data, demo = f["data"], f["data"][ep.demo]
            targets = json.loads(data.attrs["obj_of_interest"])
            assert set(targets) <= set(object_names()) and targets[0].split("_")[0] in ep.instruction
            assert demo["rewards"][-1] == 1 and demo["dones"][-1] == 1 and demo["rewards"][0] == 0
            assert demo["object_positions"].shape == (ep.num_steps, len(object_names()), 3)
            assert demo["states"].shape[0] == ep.num_steps
            assert all(demo[f"obs/{k}"].shape[0] == ep.num_steps for k in IMAGE_KEYS)
            assert set(json.loads(data.attrs["cameras"])) == set(IMAGE_KEYS)


def test_prepared_frames_are_upright_the_camera_projects_onto_the_target(simulated, tmp_path):
    cfg = PrepareConfig(height=64, width=64)
    prepare_dataset(simulated / "raw", tmp_path / "prepared", cfg)
    names = object_names()
    with PreparedDataset(tmp_path / "prepared" / "train.h5") as ds:
        assert len(ds) == 3
        for ep in ds:
            with h5py.File(simulated / "raw" / ep.source) as f:
                world_to_pixel = np.array(json.loads(f["data"].attrs["cameras"])["agentview_rgb"]["world_to_pixel"])
                target = json.loads(f["data"].attrs["obj_of_interest"])[0]
                position = f["data"][ep.demo]["object_positions"][ep.steps[0], names.index(target)]
            u, v = np.round(project(world_to_pixel, position)).astype(int)
            colour = ep.frames[0, v - 1 : v + 2, u - 1 : u + 2].reshape(-1, 3).mean(axis=0)
            expected = np.array(CUBE_COLORS[target.split("_")[0]]) * 255
            # the cube's hue where the camera says the cube is (its brightness depends on where the arrangement puts
            # it under the light): fails if the image were flipped, which puts the table or another object there
            chroma, expected_chroma = colour / colour.sum(), expected / expected.sum()
            assert np.abs(chroma - expected_chroma).max() < 0.12 and colour.max() > 60, (ep.source, colour, expected)


def _demo_in_a_fresh_process(simulated, out, overrides: dict) -> dict:
    """Demo 0 of task 0 made alone in a new process, with ``overrides`` of the stage's simulate params."""
    script = (
        "import numpy as np, yaml\n"
        "from kw.simulation.config import SimulateConfig\n"
        "from kw.simulation.tasks import make_sim_tasks\n"
        "from kw.simulation.simulate import make_demo\n"
        f"cfg = SimulateConfig(**{{**yaml.safe_load(open('params.yaml'))['simulate'], **{overrides!r}}})\n"
        "demo = make_demo(make_sim_tasks(cfg.train_tasks, cfg.eval_tasks)[0], 0, 0, cfg)\n"
        f"np.savez(r'{out}', **{{k.replace('/', '.'): v for k, v in demo.arrays.items()}})\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], cwd=simulated, env=ENV, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return dict(np.load(out))


def _stored_demo_0(simulated) -> dict:
    (suite, path), *_ = iter_suites(simulated / "raw", ["libero_90"])
    with h5py.File(path) as f:
        demo = f["data"]["demo_0"]
        return {name.replace("/", "."): demo[name][()] for name in demo if isinstance(demo[name], h5py.Dataset)} | {
            f"obs.{name}": demo["obs"][name][()] for name in demo["obs"]
        }


def test_same_seed_same_demo_in_a_fresh_process(simulated, tmp_path):
    """Demo 0 of task 0 again, alone in a new process: byte-identical to the stage's (made in a worker that
    may have run other demos first)."""
    again, stored = _demo_in_a_fresh_process(simulated, tmp_path / "again.npz", {}), _stored_demo_0(simulated)
    for key, value in again.items():
        assert stored[key].dtype == value.dtype and np.array_equal(stored[key], value), key


def test_one_camera_renders_the_same_frames_of_it(simulated, tmp_path):
    """``simulate.cameras: [agentview_rgb]`` (the tiny profile) leaves the wrist camera out and changes nothing
    else: the agent-view frames, what prepare reads, are byte-identical to a two-camera run's."""
    one = _demo_in_a_fresh_process(simulated, tmp_path / "one.npz", {"cameras": ["agentview_rgb"]})
    assert "obs.agentview_rgb" in one and "obs.eye_in_hand_rgb" not in one
    stored = _stored_demo_0(simulated)
    for key, value in one.items():
        assert np.array_equal(stored[key], value), key


def test_robosuites_full_meshes_change_the_pixels_a_little_and_nothing_else(simulated, tmp_path):
    """``simulate.mesh_detail: 1`` draws robosuite's own meshes instead of the decimated ones: every recorded
    array but the images is byte-identical (decimation touches no physics), and the frames differ, but little
    (a torn decimation scored 17.6 dB here)."""
    full = _demo_in_a_fresh_process(simulated, tmp_path / "full.npz", {"mesh_detail": 1.0})
    stored = _stored_demo_0(simulated)
    for key, value in full.items():
        if key not in ("obs.agentview_rgb", "obs.eye_in_hand_rgb"):
            assert np.array_equal(stored[key], value), key
    ours, theirs = stored["obs.agentview_rgb"].astype(float), full["obs.agentview_rgb"].astype(float)
    psnr = 10 * np.log10(255**2 / np.mean((ours - theirs) ** 2))
    assert 24 < psnr < 60, psnr


def test_frame_sanity_check_rejects_noise_and_blank_frames(simulated):
    (suite, path), *_ = iter_suites(simulated / "raw", ["libero_90"])
    frame = next(iter_task_episodes(path, suite)).frames[0]
    rng = np.random.default_rng(0)
    assert frame_is_sane(frame)
    assert not frame_is_sane(rng.integers(0, 256, frame.shape, dtype=np.uint8))
    assert not frame_is_sane(np.zeros_like(frame))


def test_the_judge_calls_every_ground_truth_video_correct(simulated, tmp_path):
    """The object-level judge's own accuracy on true videos of every task kind (the reference it is read by)."""
    from kw.data.cameras import project
    from kw.evaluation.judge import judge

    prepare_dataset(simulated / "raw", tmp_path / "prepared", PrepareConfig(height=64, width=64))
    names = object_names()
    cubes = [n for n in names if n.endswith("_cube")]
    for split in ("train", "eval"):
        with PreparedDataset(tmp_path / "prepared" / f"{split}.h5") as ds:
            for ep in ds:
                with h5py.File(simulated / "raw" / ep.source) as f:
                    camera = json.loads(f["data"].attrs["cameras"])["agentview_rgb"]
                    interest = json.loads(f["data"].attrs["obj_of_interest"])
                    positions = f["data"][ep.demo]["object_positions"][()]
                targets, dests = interest[0::2], interest[1::2]
                size = int(round(2 * camera["K"][1][2]))
                pixels = project(np.array(camera["world_to_pixel"]), positions[ep.steps[0]], (size, size), (64, 64))
                dest_px = project(
                    np.array(camera["world_to_pixel"]),
                    positions[ep.steps[-1], [names.index(d) for d in dests]],
                    (size, size),
                    (64, 64),
                )
                verdict = judge(
                    ep.frames, cubes, pixels[[names.index(c) for c in cubes]], targets, dest_px, ep.frames[0]
                )
                assert verdict.correct and verdict.placed, (ep.source, verdict)
