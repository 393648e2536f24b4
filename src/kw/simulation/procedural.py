"""A small procedural data source written in the exact LIBERO HDF5 schema (pure numpy + OpenCV).

A scripted gripper picks a named cube and places it on a named plate on a table seen by a fixed oblique
camera (``agentview_rgb``) and a wrist camera (``eye_in_hand_rgb``). It exists so that tests and the ``smoke``
profile exercise the real reader and prepare code on files with everything real LIBERO files have: language
instructions with several candidate objects, upside-down images, idle (no-op) steps at the start and while the
gripper closes or opens, and a gap in the demo numbering. The physically simulated default dataset is the
``simulate`` stage's robosuite backend; this one is its fast, dependency-free sibling.

Conventions: world frame x right, y away from the camera, z up, metres; the table top is z = 0. Steps are
0-indexed; images are rendered upright and stored rotated by 180 degrees, as LIBERO stores them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import cv2
import numpy as np

from kw.config import ConfigError
from kw.data.cameras import camera_record, project
from kw.simulation.config import SimulateConfig
from kw.readers.libero import gapped_demo_numbers, write_task_file as write_libero_file
from kw.faults import fault_point

CUBE_COLORS: Dict[str, Tuple[int, int, int]] = {
    "red": (200, 40, 40),
    "green": (40, 170, 60),
    "blue": (40, 70, 210),
    "yellow": (225, 200, 40),
}
PLATE_COLORS: Dict[str, Tuple[int, int, int]] = {"white": (235, 235, 235), "pink": (240, 150, 190)}
HOVER_Z, GRASP_Z, PLACE_Z = 0.15, 0.02, 0.05
ZOOM = 2.1  # image widths per metre at the table centre
OPEN, CLOSED = -1.0, 1.0  # gripper commands, as in LIBERO (-1 open, +1 close)


@dataclass(frozen=True)
class Task:
    """One task file: pick ``target`` (a cube colour) and put it on ``plate``; ``then`` adds a second step."""

    suite: str
    layout_seed: int
    target: str
    plate: str
    then: Optional[Tuple[str, str]] = None

    @property
    def instruction(self) -> str:
        text = f"pick up the {self.target} cube and place it on the {self.plate} plate"
        if self.then:
            text = f"{text}, then put the {self.then[0]} cube on the {self.then[1]} plate"
        return text

    @property
    def file_name(self) -> str:
        scene = f"TABLE_SCENE{self.layout_seed}"
        return f"{scene}_{self.instruction.replace(',', '').replace(' ', '_')}_demo.hdf5"


def _scene(i: int, period: int) -> int:
    """Layout seed of the ``i``-th task of a suite whose goals repeat every ``period`` tasks: the three training
    layouts first, then three new ones per further round of goals (so no two task files share a name)."""
    return i % 3 + 3 * (i // period)


def make_tasks(cfg: SimulateConfig) -> List[Task]:
    """The task files of all five suites. libero_goal reuses training layouts with other goals, libero_object
    asks for other targets, libero_spatial uses unseen layouts (seeds from 100), libero_10 chains two
    pick-and-place steps. Beyond 12 training tasks the goals repeat in new layouts."""
    cubes, plates = list(CUBE_COLORS), list(PLATE_COLORS)
    tasks = [Task("libero_90", _scene(i, 12), cubes[i % 2], plates[(i // 2) % 2]) for i in range(cfg.train_tasks)]
    for i in range(cfg.eval_tasks):
        tasks.append(Task("libero_goal", _scene(i, 12), cubes[i % 2], plates[(i // 2 + 1) % 2]))
        tasks.append(Task("libero_object", _scene(i, 6), cubes[2 + i % 2], plates[i % 2]))
        tasks.append(Task("libero_spatial", 100 + i, cubes[i % 2], plates[i % 2]))
        tasks.append(Task("libero_10", _scene(i, 6), cubes[i % 2], plates[0], then=(cubes[2 + i % 2], plates[1])))
    if max(t.layout_seed for t in tasks if t.suite != "libero_spatial") >= 100:
        raise ConfigError(
            f"simulate.train_tasks={cfg.train_tasks}, simulate.eval_tasks={cfg.eval_tasks}: the "
            "procedural backend has 99 seen layouts (at most 395 training tasks)"
        )
    names = [(t.suite, t.file_name) for t in tasks]
    assert len(set(names)) == len(names), "procedural task files must have distinct names"
    return tasks


def _layout(task: Task, rng: np.random.Generator) -> Dict[str, np.ndarray]:
    """Object centres (x, y, 0): a fixed layout per ``layout_seed`` plus a little per-demo jitter."""
    base = np.random.default_rng(task.layout_seed)
    names = [f"{c}_cube" for c in CUBE_COLORS] + [f"{p}_plate" for p in PLATE_COLORS]
    slots = np.array([(x, y) for y in (-0.12, 0.0, 0.12) for x in (-0.18, -0.06, 0.06, 0.18)])
    chosen = slots[base.permutation(len(slots))[: len(names)]]
    return {n: np.array([*(xy + rng.uniform(-0.015, 0.015, 2)), 0.0]) for n, xy in zip(names, chosen)}


def _script(task: Task, objects: Dict[str, np.ndarray], rng: np.random.Generator, cfg: SimulateConfig):
    """Waypoints (ee position, gripper command, duration in steps, object attached afterwards or None)."""
    steps: List[Tuple[np.ndarray, float, int, Optional[str]]] = []
    start = np.array([0.0, -0.2, 0.25]) + rng.uniform(-0.02, 0.02, 3)
    steps.append((start, OPEN, int(rng.integers(3, 9)), None))  # idle: no-op steps before motion
    pairs = [(task.target, task.plate)] + ([task.then] if task.then else [])
    for cube, plate in pairs:
        c, p = objects[f"{cube}_cube"], objects[f"{plate}_plate"]
        steps += [
            (c + [0, 0, HOVER_Z], OPEN, 0, None),
            (c + [0, 0, GRASP_Z], OPEN, 0, None),
            (c + [0, 0, GRASP_Z], CLOSED, 4, f"{cube}_cube"),  # close: one command change, then no-ops
            (c + [0, 0, HOVER_Z], CLOSED, 0, f"{cube}_cube"),
            (p + [0, 0, HOVER_Z], CLOSED, 0, f"{cube}_cube"),
            (p + [0, 0, PLACE_Z], CLOSED, 0, f"{cube}_cube"),
            (p + [0, 0, PLACE_Z], OPEN, 4, None),
            (p + [0, 0, HOVER_Z], OPEN, 0, None),
        ]
    moves = [i for i, s in enumerate(steps) if s[2] == 0]
    total = int(rng.integers(cfg.min_steps, cfg.max_steps + 1)) * len(pairs)
    budget = total - sum(s[2] for s in steps)
    dist = np.array([np.linalg.norm(steps[i][0] - steps[i - 1][0]) + 0.03 for i in moves])
    lengths = np.maximum(2, np.round(budget * dist / dist.sum()).astype(int))
    return [
        (pos, g, int(lengths[moves.index(i)]) if i in moves else n, att) for i, (pos, g, n, att) in enumerate(steps)
    ]


def rollout(task: Task, rng: np.random.Generator, cfg: SimulateConfig) -> Dict[str, np.ndarray]:
    """Run the script: per-step ee position, yaw, gripper command and object positions."""
    objects = _layout(task, rng)
    script = _script(task, objects, rng, cfg)
    ee, grip, yaw, objs = [], [], [], {n: [] for n in objects}
    pos, attached, theta = script[0][0].copy(), None, 0.0
    for target, command, n, attach in script:
        begin = pos.copy()
        for k in range(n):
            s = (k + 1) / n
            pos = begin + (target - begin) * (3 * s * s - 2 * s**3)  # smoothstep: starts and ends at rest
            if attached:
                objects[attached] = pos - [0, 0, GRASP_Z]
            ee.append(pos.copy())
            grip.append(command)
            yaw.append(theta)
            for name, o in objects.items():
                objs[name].append(o.copy())
        attached = attach
        theta = float(np.clip(theta + rng.uniform(-0.1, 0.1), -0.4, 0.4))
    return dict(
        ee=np.array(ee),
        grip=np.array(grip),
        yaw=np.array(yaw),
        objects=np.stack([np.array(objs[n]) for n in objects], axis=1),
        names=list(objects),
    )


def camera_parameters(size: int) -> dict:
    """The agent view's camera record (``kw.data.cameras``); it is affine (an orthographic-like oblique view from
    the front, z lifting points up the image), so ``K`` is nominal."""
    world_to_pixel = [
        [size * ZOOM, 0.0, 0.0, 0.5 * size],
        [0.0, -0.7 * ZOOM * size, -ZOOM * size, 0.72 * size],
        [0.0, 0.0, 0.0, 1.0],
    ]
    K = [[size * ZOOM, 0.0, size / 2], [0.0, size * ZOOM, size / 2], [0.0, 0.0, 1.0]]
    return camera_record(K, world_to_pixel, moving=False)


def _pixel(p: np.ndarray, size: int) -> Tuple[int, int]:
    """The agent-view pixel of world point ``p`` in cv2's fixed point (2 bits of sub-pixel precision, shift=2)."""
    u, v = project(camera_parameters(size)["world_to_pixel"], p)
    return int(round(u * 4)), int(round(v * 4))


def render(ee: np.ndarray, opening: float, objects: np.ndarray, names: List[str], size: int) -> np.ndarray:
    """Upright agent-view frame ``(size, size, 3) uint8`` of the scene at one step."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = (90, 75, 60)
    cv2.rectangle(img, (0, int(size * 0.3)), (size, size), (150, 130, 105), -1)  # table top
    half = int(0.025 * size * ZOOM * 4)
    flat = np.array([n.endswith("_plate") for n in names])
    for i in np.lexsort((-objects[:, 1], ~flat)):  # plates (flat on the table) first, then cubes far to near
        u, v = _pixel(objects[i], size)
        name = names[i]
        if name.endswith("_plate"):
            cv2.ellipse(
                img, (u, v), (int(half * 2.2), int(half * 1.2)), 0, 0, 360, PLATE_COLORS[name[:-6]], -1, cv2.LINE_AA, 2
            )
        else:
            top = _pixel(objects[i] + [0, 0, 0.035], size)
            cv2.rectangle(img, (u - half, top[1]), (u + half, v), CUBE_COLORS[name[:-5]], -1, cv2.LINE_AA, 2)
    shadow = _pixel(np.array([ee[0], ee[1], 0.0]), size)
    cv2.circle(img, shadow, int(half * 0.7), (110, 95, 75), -1, cv2.LINE_AA, 2)
    base, hand = _pixel(np.array([0.3, -0.3, 0.0]), size), _pixel(ee + [0, 0, 0.06], size)
    elbow = _pixel(np.array([0.5 * ee[0] + 0.2, 0.5 * ee[1] - 0.2, 0.3]), size)
    cv2.polylines(img, [np.array([base, elbow, hand])], False, (60, 60, 70), max(2, size // 20), cv2.LINE_AA, 2)
    tip = _pixel(ee, size)
    spread = int(4 * size * ZOOM * (0.01 + opening))
    for side in (-1, 1):
        cv2.line(
            img,
            (hand[0] + side * spread, hand[1]),
            (tip[0] + side * spread, tip[1]),
            (30, 30, 30),
            max(1, size // 40),
            cv2.LINE_AA,
            2,
        )
    return img


def _rotvec_and_quat(yaw: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Gripper pointing down (pi about x) then ``yaw`` about z: axis-angle (T, 3) and quaternion xyzw (T, 4)."""
    half = yaw / 2
    # q = qz(yaw) * qx(pi) = (cos(h) x-axis, sin(h) y-axis) with w = 0.
    quat = np.stack([np.cos(half), np.sin(half), np.zeros_like(yaw), np.zeros_like(yaw)], axis=1)
    rotvec = np.pi * quat[:, :3]  # rotation angle is pi; axis is the quaternion's vector part
    return rotvec, quat


def demo_arrays(task: Task, rng: np.random.Generator, cfg: SimulateConfig) -> Dict[str, np.ndarray]:
    """All LIBERO arrays of one demo (images upside down)."""
    r = rollout(task, rng, cfg)
    ee, grip, objects, steps = r["ee"], r["grip"], r["objects"], len(r["ee"])
    finger = np.empty(steps)
    finger[0] = 0.04
    for t in range(1, steps):  # fingers move towards the commanded width at a finite speed
        goal = 0.04 if grip[t] == OPEN else 0.012
        finger[t] = finger[t - 1] + np.clip(goal - finger[t - 1], -0.01, 0.01)
    gripper_states = np.stack([finger, -finger], axis=1)
    rotvec, quat = _rotvec_and_quat(r["yaw"])
    actions = np.zeros((steps, 7))
    actions[:-1, :3] = np.clip((ee[1:] - ee[:-1]) / 0.01, -1, 1)
    actions[:-1, 5] = np.clip((r["yaw"][1:] - r["yaw"][:-1]) / 0.05, -1, 1)
    actions[:, 6] = grip
    reach = np.hypot(ee[:, 0], ee[:, 1] + 0.45)
    joints = np.stack(
        [
            np.arctan2(ee[:, 0], ee[:, 1] + 0.45),
            np.arccos(np.clip(reach / 0.8, -1, 1)) - 0.3,
            0.0 * reach,
            -2.2 + 1.5 * reach + 2.0 * ee[:, 2],
            0.0 * reach,
            1.6 - 2.0 * ee[:, 2],
            r["yaw"] + np.pi / 4,
        ],
        axis=1,
    )
    frames = np.stack([render(ee[t], finger[t], objects[t], r["names"], cfg.image_size) for t in range(steps)])
    wrist = np.stack([_wrist_view(frames[t], ee[t], cfg.image_size) for t in range(steps)])
    rewards = np.zeros(steps, np.uint8)
    rewards[-1] = 1
    return {
        "actions": actions,
        "states": np.concatenate([ee, gripper_states, objects.reshape(steps, -1)], axis=1),
        "robot_states": np.concatenate([gripper_states, ee, quat], axis=1),
        "rewards": rewards,
        "dones": rewards.copy(),
        "obs/agentview_rgb": frames[:, ::-1, ::-1],
        "obs/eye_in_hand_rgb": wrist[:, ::-1, ::-1],
        "obs/ee_pos": ee,
        "obs/ee_ori": rotvec,
        "obs/ee_states": np.concatenate([ee, rotvec], axis=1),
        "obs/gripper_states": gripper_states,
        "obs/joint_states": joints,
        "object_positions": objects,
    }


def _wrist_view(frame: np.ndarray, ee: np.ndarray, size: int) -> np.ndarray:
    """Wrist camera stand-in: a zoomed crop of the agent view around the gripper tip, closer when lower."""
    u, v = (c / 4 for c in _pixel(ee, size))
    half = size * (0.18 + 0.6 * ee[2])
    m = np.float32(
        [
            [size / (2 * half), 0, size / 2 - u * size / (2 * half)],
            [0, size / (2 * half), size / 2 - v * size / (2 * half)],
        ]
    )
    return cv2.warpAffine(frame, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def write_task_file(path: str | Path, task: Task, task_index: int, cfg: SimulateConfig) -> int:
    """Write one task file with ``cfg.demos_per_task`` (training) or ``cfg.eval_demos_per_task`` demos; returns
    the number written.

    Demo numbers skip one value (as real LIBERO files can) when there are at least 3 demos.
    """
    numbers = gapped_demo_numbers(
        cfg.demos_per_task if task.suite == "libero_90" else cfg.eval_demos_per_task, task_index
    )
    demos = ((n, demo_arrays(task, np.random.default_rng([cfg.seed, task_index, n]), cfg)) for n in numbers)
    return write_libero_file(
        path,
        task.instruction,
        "procedural_pick_place",
        {"env_name": "procedural", "env_kwargs": {"camera_heights": cfg.image_size}},
        task.file_name.replace("_demo.hdf5", ".bddl"),
        demos,
        {
            "obj_of_interest": [
                f"{c}_{kind}"
                for pair in [(task.target, task.plate)] + ([task.then] if task.then else [])
                for c, kind in zip(pair, ("cube", "plate"))
            ],
            "object_names": [f"{c}_cube" for c in CUBE_COLORS] + [f"{p}_plate" for p in PLATE_COLORS],
            "cameras": {"agentview_rgb": camera_parameters(cfg.image_size)},
        },
    )


def generate(out_dir: str | Path, cfg: SimulateConfig) -> dict:
    """Write every suite folder under ``out_dir``; returns per-task counts for meta.json."""
    out_dir = Path(out_dir)
    tasks = make_tasks(cfg)
    summary = []
    for i, task in enumerate(tasks):
        (out_dir / task.suite).mkdir(parents=True, exist_ok=True)
        n = write_task_file(out_dir / task.suite / task.file_name, task, i, cfg)
        fault_point("simulate.task")
        summary.append({"suite": task.suite, "file": task.file_name, "instruction": task.instruction, "demos": n})
    return {"tasks": summary, "episodes": sum(t["demos"] for t in summary)}
