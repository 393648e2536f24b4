"""The LeRobot column mapping (params section ``data.lerobot``): which columns of a LeRobot dataset become our
episode fields, and the ``column[a:b]`` slice syntax of its entries."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple

from kw.config import ConfigError, check
from kw.readers.libero import IMAGE_KEYS, STATE_KEYS


_COLUMN_RE = re.compile(r"^(?P<column>[^\[\]]+?)(\[(?P<start>\d*):(?P<stop>\d*)\])?$")


def parse_column(spec: str) -> Tuple[str, Optional[slice]]:
    """``"observation.state[0:3]"`` -> ``("observation.state", slice(0, 3))``; ``"action"`` -> ``("action", None)``."""
    m = _COLUMN_RE.match(spec.strip())
    if not m:
        raise ValueError(f"{spec!r}: expected a column name, optionally with a slice, e.g. observation.state[0:3]")
    if m.group(2) is None:
        return m.group("column"), None
    start, stop = m.group("start"), m.group("stop")
    return m.group("column"), slice(int(start) if start else None, int(stop) if stop else None)


@dataclass
class LerobotKeys:
    """Which LeRobot columns become our episode fields (section ``data.lerobot``; read by ``prepare`` when
    ``data.source=lerobot``). The defaults fit LeRobot's LIBERO conversions (``observation.images.image`` and
    ``wrist_image``, an 8-d ``observation.state`` = end-effector position 3, axis-angle 3, gripper 2, a 7-d
    ``action``). They hold no joint angles: map ``joint_states`` to a column that has them, or set
    ``keyframes.state_keys=[ee_pos,gripper_states]``."""

    # LIBERO camera name (prepare.camera) -> image feature
    cameras: Dict[str, str] = field(
        default_factory=lambda: {
            "agentview_rgb": "observation.images.image",
            "eye_in_hand_rgb": "observation.images.wrist_image",
        }
    )
    # our state name -> "column" or "column[a:b]"
    states: Dict[str, str] = field(
        default_factory=lambda: {
            "ee_pos": "observation.state[0:3]",
            "ee_ori": "observation.state[3:6]",
            "gripper_states": "observation.state[6:8]",
        }
    )
    action: str = "action"

    def __post_init__(self) -> None:
        unknown = [c for c in self.cameras if c not in IMAGE_KEYS]
        check(not unknown, "data.lerobot.cameras", dict(self.cameras), f"unknown {unknown}; expected {IMAGE_KEYS}")
        unknown = [n for n in self.states if n not in STATE_KEYS]
        check(
            not unknown,
            "data.lerobot.states",
            dict(self.states),
            f"unknown {unknown}; expected names from {list(STATE_KEYS)}",
        )
        check(len(self.states) > 0, "data.lerobot.states", dict(self.states), "must not be empty")
        for name, spec in self.states.items():
            try:
                parse_column(spec)
            except ValueError as err:
                raise ConfigError(f"data.lerobot.states.{name}={spec!r}: {err}") from None
        check(bool(self.action.strip()), "data.lerobot.action", self.action, "must not be empty")
