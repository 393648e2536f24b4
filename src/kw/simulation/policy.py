"""Scripted waypoint policy for the simulated pick-and-place demos (pure numpy; no simulator import).

A demo is a list of ``Waypoint``s: approach above the source, descend, grasp, lift, move above the destination,
descend, release, retreat, repeated per step of the task. Targets are given relative to an object and resolved
against the objects' *current* positions every control step, so a cube that slid during the grasp is still
followed. Each waypoint is left once the end effector is within ``tolerance`` of it (or after its step budget),
then held for ``hold`` steps with the gripper command given (how grasp and release wait for the fingers).

Actions follow LIBERO / robosuite OSC_POSE: ``(7,) float64`` = delta position in [-1, 1] (1 = 5 cm per control
step), delta rotation (kept 0: the gripper keeps pointing down), gripper command (-1 open, +1 close).
Randomised per demo from the caller's generator: speed, approach and lift heights, hold times, idle steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np

from kw.simulation.scene import CUBE_HALF, TABLE_TOP
from kw.simulation.tasks import SimTask, top_height

OPEN, CLOSE = -1.0, 1.0
ACTION_SCALE = 0.05  # metres per unit of delta-position action (robosuite OSC_POSE default output_max)


@dataclass(frozen=True)
class Waypoint:
    """Go to ``offset`` from object ``ref`` with gripper command ``gripper``; ``z_from`` says what the offset's
    height is measured from: ``table`` (the table top: hover heights that must not follow a lifted cube),
    ``top`` (the object's top surface) or ``centre``. With ``ref`` None, ``offset`` is the absolute target."""

    ref: Optional[str]
    offset: np.ndarray  # (3,) metres
    gripper: float
    hold: int = 0  # control steps to stay once reached
    budget: int = 80  # control steps allowed to get there
    tolerance: float = 0.008  # metres
    z_from: str = "table"


def plan(task: SimTask, start: np.ndarray, rng: np.random.Generator) -> List[Waypoint]:
    """Waypoints of one demo of ``task`` from end-effector position ``start`` (3,) metres."""
    hover = float(rng.uniform(0.14, 0.18))  # above the table top: clears a cube held over a cube
    points = [Waypoint(None, start.copy(), OPEN, hold=int(rng.integers(2, 7)), budget=0)]  # idle no-ops
    grasp = np.array([0.0, 0.0, rng.uniform(-0.004, 0.002)])  # fingertips about the cube's centre
    place = np.array([0.0, 0.0, CUBE_HALF + 0.008])  # held cube's centre a few mm above the destination
    for step in task.steps:
        points += [
            Waypoint(step.source, np.array([0, 0, hover]), OPEN, tolerance=0.015),
            Waypoint(step.source, grasp, OPEN, hold=int(rng.integers(1, 3)), z_from="centre"),
            Waypoint(step.source, grasp, CLOSE, hold=int(rng.integers(8, 11)), budget=0, z_from="centre"),
            Waypoint(step.source, np.array([0, 0, hover + 0.02]), CLOSE, tolerance=0.015),
            Waypoint(step.dest, np.array([0, 0, hover + 0.03]), CLOSE, tolerance=0.012),
            Waypoint(step.dest, place, CLOSE, hold=2, z_from="top"),
            Waypoint(step.dest, place, OPEN, hold=int(rng.integers(6, 9)), budget=0, z_from="top"),
            Waypoint(step.dest, np.array([0, 0, hover]), OPEN, tolerance=0.015),
        ]
    return points


class ScriptedPolicy:
    """Follows ``waypoints`` with a saturated proportional controller; ``act`` returns None when finished."""

    def __init__(self, waypoints: List[Waypoint], speed: float):
        self.waypoints, self.speed = waypoints, speed  # speed: max action norm per step (x 5 cm)
        self.index, self.steps_here, self.held = 0, 0, 0

    def target(self, positions: Dict[str, np.ndarray]) -> np.ndarray:
        """Current waypoint's target position (3,) metres."""
        w = self.waypoints[self.index]
        if w.ref is None:
            return w.offset
        base = positions[w.ref].copy()
        if w.z_from == "top":
            base[2] = top_height(w.ref, base[2])
        elif w.z_from == "table":
            base[2] = TABLE_TOP
        return base + w.offset

    def act(self, ee_pos: np.ndarray, positions: Dict[str, np.ndarray]) -> Optional[np.ndarray]:
        """One OSC_POSE action ``(7,)`` towards the current waypoint, or None when the demo is over."""
        while self.index < len(self.waypoints):
            w = self.waypoints[self.index]
            error = self.target(positions) - ee_pos
            reached = np.linalg.norm(error) < w.tolerance or self.steps_here >= w.budget
            if reached and self.held >= w.hold:
                self.index, self.steps_here, self.held = self.index + 1, 0, 0
                continue
            action = np.zeros(7)
            if reached:
                self.held += 1
                if w.ref is not None:  # keep correcting gently while holding
                    action[:3] = np.clip(error / ACTION_SCALE, -0.3, 0.3)
            else:
                self.steps_here += 1
                move = error / ACTION_SCALE * 5.0  # gain 5: saturates until about 1 cm away (OSC lags)
                norm = np.linalg.norm(move)
                action[:3] = move * min(1.0, self.speed / norm) if norm > 0 else move
            if w.ref is None:
                action[:3] = 0.0  # idle steps are exact no-ops
            action[6] = w.gripper
            return action
        return None
