"""Contact sheets of a generated (or any LIBERO) dataset: one PNG per task file, for a person to look at.

``<out>/<suite>/<task>.png``: eight evenly spaced steps of the file's first demo, agent view on the first row and
wrist view on the second, turned upright (LIBERO stores images rotated by 180 degrees), step index printed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from kw.data.cameras import upright
from kw.readers.libero import (
    IMAGE_KEYS,
    demo_keys,
    iter_suites,
    open_task_file,
    read_episode,
    read_instruction,
    task_name,
)
from kw.visual.sheets import contact_sheet

SHEET_STEPS = 8


def write_contact_sheets(raw_root: str | Path, suites: Sequence[str], out_dir: str | Path) -> int:
    """One sheet per task file under ``raw_root``; returns the number written."""
    out_dir, count = Path(out_dir), 0
    for suite, path in iter_suites(raw_root, suites):
        with open_task_file(path) as f:
            demo = demo_keys(f, path)[0]
            instruction = read_instruction(f, path)
            views = [
                read_episode(f, path, suite, demo, instruction, camera)
                for camera in IMAGE_KEYS
                if f"obs/{camera}" in f["data"][demo]
            ]  # the cameras simulated (simulate.cameras)
        steps = np.linspace(0, views[0].num_steps - 1, SHEET_STEPS).round().astype(int)
        frames = np.concatenate([upright(v.frames) for v in views])
        sheet = contact_sheet(frames, [steps + i * views[0].num_steps for i in range(len(views))])
        (out_dir / suite).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out_dir / suite / f"{task_name(path)}.png"), sheet)
        count += 1
    return count
