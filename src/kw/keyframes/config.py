"""Config of the ``keyframes`` stage (section ``keyframes``) and the top-level ``keyframe_ratio``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List

from kw.config import check


SELECTIONS = ("rdp", "uniform")


@dataclass
class KeyframesConfig:
    """Key-frame selection (section ``keyframes``; the budget is the top-level ``keyframe_ratio``)."""

    selection: str = "rdp"  # rdp: turning points of the state trajectory (the paper); uniform: the ablation
    # State vector for RDP, the paper's (section 3.2): end-effector position and joint angles, plus the gripper
    # opening so that grasps and releases count (LIBERO keeps it beside the joints in robot_states).
    state_keys: List[str] = field(default_factory=lambda: ["ee_pos", "joint_states", "gripper_states"])
    # Our addition to the paper: z-score each dimension with training-split statistics, so that metres, radians
    # and finger openings weigh alike in RDP's distances (the paper does not say how it mixes the units).
    normalise_states: bool = True
    frame_multiple: int = 8  # K - 1 must be a multiple of this (CogVideoX1.5's VAE: 8); 1 = any K
    plot_episodes: int = 3  # episodes per split drawn in reports/keyframes

    def __post_init__(self) -> None:
        check(self.selection in SELECTIONS, "keyframes.selection", self.selection, f"expected one of {SELECTIONS}")
        check(
            len(self.state_keys) > 0 and len(set(self.state_keys)) == len(self.state_keys),
            "keyframes.state_keys",
            self.state_keys,
            "must be a non-empty list without repeats",
        )
        from kw.readers.libero import STATE_KEYS

        unknown = [k for k in self.state_keys if k not in STATE_KEYS]
        check(
            not unknown,
            "keyframes.state_keys",
            self.state_keys,
            f"unknown {unknown}; expected names from {sorted(STATE_KEYS)}",
        )
        check(self.frame_multiple >= 1, "keyframes.frame_multiple", self.frame_multiple, "must be >= 1")
        check(self.plot_episodes >= 0, "keyframes.plot_episodes", self.plot_episodes, "must be >= 0")


def check_keyframe_ratio(ratio: float) -> float:
    """``keyframe_ratio`` is the share of an episode's frames kept as key frames, in (0, 1]."""
    check(
        isinstance(ratio, (int, float)) and not isinstance(ratio, bool) and 0.0 < ratio <= 1.0,
        "keyframe_ratio",
        ratio,
        "must be a number in (0, 1] (1.0 is the frame-to-frame baseline)",
    )
    return float(ratio)
