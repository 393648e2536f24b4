"""The physically simulated default dataset: scripted robosuite demos written as LIBERO task files.

One demo is made in two passes. The physics pass runs the scripted policy (``kw.simulation.policy``) in the scene
of ``kw.simulation.scene`` and records, per control step (20 Hz), the observation *before* the action as LIBERO
does, the action and the flattened MuJoCo state. The simulator judges success (``kw.simulation.tasks``); failed
attempts are retried with the next seed and never rendered. The render pass restores each recorded state and
renders the cameras of ``simulate.cameras`` (LIBERO's two by default), so only kept demos pay for images (measured
on a 2-core EPYC: the CPU renderer about 5 ms a 128 px frame and camera at ``mesh_detail`` 0.2, physics about 13 ms
a control step, mostly robosuite's Python controller). Every frame is checked for GL garbage (``frame_is_sane``)
before it is written.

Demos run in worker processes (one simulator and GL context each); results are consumed in job order, so the
files do not depend on the worker count. Demo ``n`` of task ``i``, attempt ``a``, stands in arrangement
``kw.simulation.tasks.arrangement_number(seed, task, n, a, ...)`` (its own: no two demos share one) and uses
``numpy.random.default_rng([seed, i, n, a])`` for placement jitter, cube yaws, speed and timing.

Extras beyond LIBERO's keys, for evaluation: ``data.attrs``: ``obj_of_interest`` (JSON list, as LIBERO's bddl
files name them), ``object_names`` (JSON), ``cameras`` (JSON: intrinsics/extrinsics per camera, see
``sim_scene.camera_parameters``); per demo ``object_positions (T, O, 3) float64`` metres, world frame. ``meta.json``
lists each task's arrangement numbers and counts the distinct arrangements per suite.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, Optional, Sequence, Tuple

import numpy as np
from tqdm import tqdm

from kw.simulation import scene as sim_scene
from kw.data.cameras import upright
from kw.simulation.config import SimulateConfig
from kw.readers.libero import gapped_demo_numbers, write_task_file
from kw.simulation.policy import ScriptedPolicy, plan
from kw.simulation.tasks import ATTEMPTS, SimTask, arrangement_number, arrangement_positions, make_sim_tasks, task_done
from kw.faults import fault_point

log = logging.getLogger(__name__)
SETTLE_STEPS = 5  # unrecorded zero-action steps after placing the objects
MAX_ATTEMPTS = ATTEMPTS  # seeds tried per demo (each its own arrangement) before the demo number is left out
STEP_LIMIT = 260  # control steps per task step before the attempt counts as failed


class RenderError(RuntimeError):
    """A rendered frame is not an image (GL garbage); names the task, demo, camera and step."""


def frame_is_sane(frame: np.ndarray) -> bool:
    """A real render is mostly smooth and not flat. Noise from a broken GL context has neighbouring pixels that
    differ by ~85 grey levels on average (uniform noise); our scenes stay below ~10; a blank buffer has std 0."""
    f = frame.astype(np.int16)
    roughness = np.abs(np.diff(f, axis=1)).mean()
    return bool(roughness < 40 and f.std() > 2)


@dataclass
class Demo:
    """One successful demo: LIBERO arrays (images upside down) and how many attempts it took."""

    arrays: Dict[str, np.ndarray]
    attempts: int
    arrangement: int  # the number in the task's arrangement space (kw.simulation.tasks)


_ENV = None


def _env(cfg: SimulateConfig):
    """This process's one environment (created once: a second GL context in a process breaks rendering)."""
    global _ENV
    if _ENV is None:
        _ENV = sim_scene.make_env(cfg.image_size, cfg.mesh_detail)
        _ENV.reset()
    return _ENV


def run_physics(
    env, task: SimTask, arrangement: int, rng: np.random.Generator, min_steps: int
) -> Optional[Dict[str, np.ndarray]]:
    """Physics pass of one attempt in ``arrangement`` (a number of the task's arrangement space); returns the
    per-step arrays (no images) if the task succeeded, else None."""
    env.reset()
    positions, yaws = arrangement_positions(task, arrangement, rng)
    sim_scene.place_objects(env, positions, yaws)
    for _ in range(SETTLE_STEPS):
        obs, *_ = env.step(np.zeros(7))
    speed = float(rng.uniform(0.7, 0.95))  # x 5 cm per step; the OSC moves ~1/4 of it
    policy = ScriptedPolicy(plan(task, obs["robot0_eef_pos"].copy(), rng), speed)
    names = sim_scene.object_names()
    rec = {k: [] for k in ("ee_pos", "ee_quat", "gripper", "joints", "states", "actions", "objects", "done")}
    while True:
        objects = sim_scene.object_positions(env)
        by_name = dict(zip(names, objects))
        action = policy.act(obs["robot0_eef_pos"], by_name)
        if action is None or len(rec["actions"]) >= STEP_LIMIT * len(task.steps):
            break
        rec["ee_pos"].append(obs["robot0_eef_pos"].copy())
        rec["ee_quat"].append(obs["robot0_eef_quat"].copy())  # xyzw
        rec["gripper"].append(obs["robot0_gripper_qpos"].copy())
        rec["joints"].append(obs["robot0_joint_pos"].copy())
        rec["states"].append(env.sim.get_state().flatten())
        rec["objects"].append(objects)
        rec["done"].append(task_done(task, by_name))
        rec["actions"].append(action)
        obs, *_ = env.step(action)
    final = dict(zip(names, sim_scene.object_positions(env)))
    if action is not None or not task_done(task, final) or len(rec["actions"]) < min_steps:
        return None
    return {k: np.asarray(v) for k, v in rec.items()}


def render_pass(
    env, states: np.ndarray, size: int, where: str, cameras: Sequence[str] = tuple(sim_scene.CAMERAS)
) -> Dict[str, np.ndarray]:
    """Restore each flattened state ``(T, S)`` and render ``cameras`` (LIBERO keys): ``{key: (T, size, size, 3)
    uint8}`` upright. Raises :class:`RenderError` on a frame that is not an image."""
    frames = {key: np.empty((len(states), size, size, 3), np.uint8) for key in cameras}
    for t, state in enumerate(states):
        env.sim.set_state_from_flattened(state)
        env.sim.forward()
        for key, out in frames.items():
            out[t] = sim_scene.render_upright(env, key, size)
            if not frame_is_sane(out[t]):
                raise RenderError(
                    f"{where}: camera {key}, step {t}: rendered frame is noise or blank "
                    f"(broken GL context? MUJOCO_GL={os.environ.get('MUJOCO_GL')})"
                )
    return frames


def libero_arrays(rec: Dict[str, np.ndarray], frames: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """LIBERO's keys from one recorded demo; images rotated by 180 degrees, as LIBERO stores them."""
    from robosuite.utils.transform_utils import quat2axisangle

    ee_ori = np.stack([quat2axisangle(q) for q in rec["ee_quat"]])
    steps = len(rec["actions"])
    rewards = rec["done"].astype(np.uint8)
    dones = np.zeros(steps, np.uint8)
    dones[-1] = 1
    arrays = {
        "actions": rec["actions"],
        "states": rec["states"],
        "robot_states": np.concatenate([rec["gripper"], rec["ee_pos"], rec["ee_quat"]], axis=1),
        "rewards": rewards,
        "dones": dones,
        "obs/ee_pos": rec["ee_pos"],
        "obs/ee_ori": ee_ori,
        "obs/ee_states": np.concatenate([rec["ee_pos"], ee_ori], axis=1),
        "obs/gripper_states": rec["gripper"],
        "obs/joint_states": rec["joints"],
        "object_positions": rec["objects"],
    }
    for key, upright_frames in frames.items():  # stored as LIBERO stores them (rot180 is its own inverse)
        arrays[f"obs/{key}"] = upright(upright_frames)
    return arrays


def make_demo(task: SimTask, task_index: int, number: int, cfg: SimulateConfig) -> Optional[Demo]:
    """Up to ``MAX_ATTEMPTS`` seeded attempts; the first success is rendered. None if all fail."""
    env = _env(cfg)
    demos = cfg.demos_per_task if task.suite == "libero_90" else cfg.eval_demos_per_task
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([cfg.seed, task_index, number, attempt])
        arrangement = arrangement_number(cfg.seed, task, number, attempt, demos)
        rec = run_physics(env, task, arrangement, rng, cfg.min_steps)
        if rec is not None:
            frames = render_pass(env, rec["states"], cfg.image_size, f"{task.file_name} demo_{number}", cfg.cameras)
            return Demo(libero_arrays(rec, frames), attempt + 1, arrangement)
    return None


def _job(args: Tuple[SimTask, int, int, SimulateConfig]) -> Optional[Demo]:
    return make_demo(*args)


def _results(jobs: list, workers: int) -> Iterator[Optional[Demo]]:
    if workers <= 1:
        yield from map(_job, jobs)
        return
    # spawn: each worker starts clean and creates its own GL context.
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(_job, jobs)


def generate(out_dir: str | Path, cfg: SimulateConfig) -> dict:
    """Write every suite folder under ``out_dir``; returns per-task counts and success rates for meta.json."""
    out_dir = Path(out_dir)
    tasks = make_sim_tasks(cfg.train_tasks, cfg.eval_tasks)
    per_task = [
        (i, t, gapped_demo_numbers(cfg.demos_per_task if t.suite == "libero_90" else cfg.eval_demos_per_task, i))
        for i, t in enumerate(tasks)
    ]
    jobs = [(t, i, n, cfg) for i, t, numbers in per_task for n in numbers]
    results = _results(jobs, cfg.workers)
    progress = tqdm(total=len(jobs), desc="simulate", unit="demo", mininterval=5)
    summary = []
    env_args = {
        "env_name": "kw_table_top",
        "robot": "Panda",
        "controller": "OSC_POSE",
        "control_freq": 20,
        "camera_heights": cfg.image_size,
        "camera_widths": cfg.image_size,
    }
    for i, task, numbers in per_task:
        counts = {"attempts": 0, "failed_demos": 0}
        arrangements = []

        def demos() -> Iterator[Tuple[int, Dict[str, np.ndarray]]]:
            for n in numbers:
                demo = next(results)
                progress.update()
                if demo is None:
                    counts["attempts"] += MAX_ATTEMPTS
                    counts["failed_demos"] += 1
                    continue
                counts["attempts"] += demo.attempts
                arrangements.append(demo.arrangement)
                yield n, demo.arrays

        (out_dir / task.suite).mkdir(parents=True, exist_ok=True)
        extra = {
            "obj_of_interest": task.objects_of_interest,
            "object_names": sim_scene.object_names(),
            "cameras": sim_scene.camera_parameters(_camera_env(cfg), cfg.image_size),
        }
        written = write_task_file(
            out_dir / task.suite / task.file_name,
            task.instruction,
            "kw_table_top",
            env_args,
            task.file_name.replace("_demo.hdf5", ".bddl"),
            demos(),
            extra,
        )
        summary.append(
            {
                "suite": task.suite,
                "file": task.file_name,
                "instruction": task.instruction,
                "demos": written,
                "attempts": counts["attempts"],
                "failed_demos": counts["failed_demos"],
                "success_rate": round(written / max(1, counts["attempts"]), 4),
                "arrangements": arrangements,
            }
        )
        log.info("%s: %d demos, success rate %.2f", task.file_name, written, summary[-1]["success_rate"])
        fault_point("simulate.task")
    results.close()  # shuts the worker pool down
    progress.close()
    return {"tasks": summary, "episodes": sum(t["demos"] for t in summary), "arrangements": count_arrangements(summary)}


def count_arrangements(summary: Sequence[dict]) -> Dict[str, int]:
    """Distinct arrangements per suite over the written demos (``{suite: count}``; a spatial arrangement is
    numbered in its own space, so keyed with its suite)."""
    seen: Dict[str, set] = {}
    for task in summary:
        seen.setdefault(task["suite"], set()).update(task["arrangements"])
    return {suite: len(numbers) for suite, numbers in sorted(seen.items())}


def _camera_env(cfg: SimulateConfig):
    """Camera parameters depend only on the scene; read them from this process's environment after a reset."""
    env = _env(cfg)
    env.reset()
    return env
