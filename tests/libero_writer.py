"""Test helper: small LIBERO-schema task files (``data/<demo>/...`` groups, ``problem_info`` with the
instruction), written by the project itself. No pytest import: ``make fuzz`` runs with only ``make install``'s
packages (tests/readers/fuzz_readers.py uses these writers)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict

import h5py
import numpy as np


def marked_demo(steps: int = 100, size: int = 64, idle: int = 0) -> Dict[str, np.ndarray]:
    """A demo whose UPRIGHT frame t has a top-left block of value ``t % 250 + 1`` on a black image, stored
    rotated by 180 degrees as LIBERO does; every state's first column is the step index, so both the image
    orientation and the frame/state alignment can be read back after preparation. ``idle`` leading steps
    are motionless (no-ops)."""
    upright = np.zeros((steps, size, size, 3), np.uint8)
    for t in range(steps):
        upright[t, : size // 2, : size // 4] = t % 250 + 1
    actions = np.zeros((steps, 7))
    actions[idle:, 0] = 0.5
    actions[:, 6] = -1.0
    idx = np.arange(steps, dtype=np.float64)[:, None]

    def col(width: int) -> np.ndarray:
        return np.concatenate([idx, np.zeros((steps, width - 1))], axis=1)

    return {
        "actions": actions,
        "states": col(12),
        "robot_states": col(9),
        "rewards": np.zeros(steps),
        "dones": np.zeros(steps),
        "obs/agentview_rgb": upright[:, ::-1, ::-1].copy(),
        "obs/eye_in_hand_rgb": upright[:, ::-1, ::-1].copy(),
        "obs/ee_pos": col(3),
        "obs/ee_ori": col(3),
        "obs/ee_states": col(6),
        "obs/gripper_states": col(2),
        "obs/joint_states": col(7),
    }


def write_libero(
    path: Path,
    demos: Dict[str, Dict[str, np.ndarray]],
    instruction: str = "lift the red cube",
    problem_info: object = None,
) -> Path:
    """Write a LIBERO task file with the given demo groups (arrays keyed by their path in the demo)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        info = {"language_instruction": instruction} if problem_info is None else problem_info
        if info != "omit":
            data.attrs["problem_info"] = info if isinstance(info, str) else json.dumps(info)
        data.attrs["env_args"] = json.dumps({"env_name": "test"})
        data.attrs["bddl_file_name"] = path.stem + ".bddl"
        for name, arrays in demos.items():
            g = data.create_group(name)
            for key, value in arrays.items():
                g.create_dataset(key, data=value)
    return path
