"""The robosuite table-top scene of the ``simulate`` stage's physical backend (robosuite 1.5 + MuJoCo 3.3).

A Panda arm with its default OSC_POSE controller faces a table holding four coloured cubes and two plates. All
tasks share this one scene; a task only chooses a layout and a goal, so one environment per worker process
serves every task (a second GL context in one process has been seen to turn every frame into noise).

Conventions:
- World frame as robosuite's: x from the robot base towards the agent-view camera, z up, metres; the table top
  is at ``TABLE_TOP`` (z = 0.8).
- Object placement is ours, not robosuite's samplers: ``place_objects`` sets every free joint from the layout the
  caller computed with its own seeded generator, so the same seed gives the same scene.
- ``render_upright`` returns ``(H, W, 3) uint8`` images with row 0 at the top (MuJoCo's OpenGL buffer is
  bottom-up); LIBERO files store these rotated by 180 degrees, which is the writer's business.
- Rendering is tuned for CPU (llvmpipe/OSMesa): no multisampling and no reflections (about 5x faster per frame,
  measured on this kind of machine), shadows kept so that heights stay readable, and the robot's visual meshes
  drawn with ``mesh_detail`` of their triangles (``kw.simulation.meshes``; the physics is unchanged).
"""

from __future__ import annotations

import logging
import os
from typing import Dict, List

import numpy as np

from kw.data.cameras import camera_record
from kw.simulation.meshes import decimate_visual_meshes

log = logging.getLogger(__name__)

CUBE_COLORS: Dict[str, tuple] = {
    "red": (0.85, 0.12, 0.12),
    "green": (0.15, 0.7, 0.2),
    "blue": (0.15, 0.3, 0.9),
    "yellow": (0.95, 0.8, 0.1),
}
PLATE_COLORS: Dict[str, tuple] = {"black": (0.12, 0.12, 0.14), "pink": (0.98, 0.55, 0.75)}
CUBE_HALF = 0.02  # metres
PLATE_RADIUS, PLATE_HALF_HEIGHT = 0.05, 0.006
TABLE_SIZE = (0.8, 0.8, 0.05)
TABLE_TOP = 0.8  # robosuite's table_offset is the top surface
AGENTVIEW_FOVY = 36  # degrees; robosuite uses 45, which leaves the cubes a few pixels wide at 64x64
OFFSCREEN_SIZE = 256  # the offscreen buffer (robosuite: 640x480); renders up to this size
CAMERAS = {"agentview_rgb": "agentview", "eye_in_hand_rgb": "robot0_eye_in_hand"}


def object_names() -> List[str]:
    """Scene objects in a fixed order: cubes then plates, e.g. ``red_cube``, ``white_plate``."""
    return [f"{c}_cube" for c in CUBE_COLORS] + [f"{p}_plate" for p in PLATE_COLORS]


def make_env(image_size: int, mesh_detail: float = 1.0):
    """Build the table-top environment (imports robosuite lazily: it is the optional ``sim`` extra); its visual
    meshes keep ``mesh_detail`` of their triangles (1 draws robosuite's)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
    from robosuite.models.arenas import TableArena
    from robosuite.models.objects import BoxObject, CylinderObject
    from robosuite.models.tasks import ManipulationTask

    class TableTopEnv(ManipulationEnv):
        """Panda, four cubes, two plates; no reward logic (success is judged by ``kw.simulation.tasks``)."""

        def __init__(self):
            self.objects = {}
            super().__init__(
                robots="Panda",
                has_renderer=False,
                has_offscreen_renderer=True,
                use_camera_obs=False,
                control_freq=20,
                horizon=100_000,
                ignore_done=True,
                hard_reset=False,
                initialization_noise=None,
                camera_names=list(CAMERAS.values()),
                camera_heights=image_size,
                camera_widths=image_size,
                lite_physics=True,
            )

        def _load_model(self):
            super()._load_model()
            robot = self.robots[0].robot_model
            robot.set_base_xpos(robot.base_xpos_offset["table"](TABLE_SIZE[0]))
            arena = TableArena(table_full_size=TABLE_SIZE, table_offset=(0, 0, 0.8))
            arena.set_origin([0, 0, 0])
            for name, rgb in CUBE_COLORS.items():
                self.objects[f"{name}_cube"] = BoxObject(
                    name=f"{name}_cube", size=[CUBE_HALF] * 3, rgba=[*rgb, 1], density=200, friction=(2, 5e-3, 1e-4)
                )
            for name, rgb in PLATE_COLORS.items():
                self.objects[f"{name}_plate"] = CylinderObject(
                    name=f"{name}_plate", size=[PLATE_RADIUS, PLATE_HALF_HEIGHT], rgba=[*rgb, 1], density=2000
                )
            self.model = ManipulationTask(
                mujoco_arena=arena, mujoco_robots=[robot], mujoco_objects=list(self.objects.values())
            )
            _fast_visuals(self.model.root)
            if mesh_detail < 1:
                counts = decimate_visual_meshes(self.model.root, mesh_detail)
                log.info(
                    "robot visual meshes: %d meshes decimated, %d -> %d triangles (mesh_detail %g)",
                    counts.meshes,
                    counts.faces_before,
                    counts.faces_after,
                    mesh_detail,
                )

        def _setup_references(self):
            super()._setup_references()
            self.body_ids = {n: self.sim.model.body_name2id(o.root_body) for n, o in self.objects.items()}

        def reward(self, action=None):
            return 0.0

    return TableTopEnv()


def _fast_visuals(root) -> None:
    """No multisampling, no reflections (the CPU renderer's cost is mostly these); a narrower agent view."""
    visual = root.find("visual")
    if visual is None:
        import xml.etree.ElementTree as ET

        visual = ET.SubElement(root, "visual")
    quality = visual.find("quality")
    if quality is None:
        import xml.etree.ElementTree as ET

        quality = ET.SubElement(visual, "quality")
    quality.set("offsamples", "0")
    glob = visual.find("global")
    if glob is None:
        import xml.etree.ElementTree as ET

        glob = ET.SubElement(visual, "global")
    glob.set("offwidth", str(OFFSCREEN_SIZE))
    glob.set("offheight", str(OFFSCREEN_SIZE))
    for camera in root.iter("camera"):
        if camera.get("name") == "agentview":
            camera.set("fovy", str(AGENTVIEW_FOVY))
    for material in root.iter("material"):
        material.set("reflectance", "0")


def place_objects(env, positions: Dict[str, np.ndarray], yaws: Dict[str, float]) -> None:
    """Put each object at ``positions[name]`` ``(x, y)`` metres on the table with yaw ``yaws[name]`` radians."""
    for name, obj in env.objects.items():
        half = CUBE_HALF if name.endswith("_cube") else PLATE_HALF_HEIGHT
        x, y = positions[name]
        yaw = yaws.get(name, 0.0)
        quat_wxyz = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        env.sim.data.set_joint_qpos(obj.joints[0], np.array([x, y, TABLE_TOP + half + 1e-3, *quat_wxyz]))
    env.sim.forward()


def object_positions(env) -> np.ndarray:
    """Current centres of all objects ``(O, 3) float64`` metres, in ``object_names()`` order."""
    return np.stack([env.sim.data.body_xpos[env.body_ids[n]] for n in object_names()]).copy()


def render_upright(env, camera: str, size: int) -> np.ndarray:
    """One ``(size, size, 3) uint8`` frame from ``camera`` (a LIBERO key in ``CAMERAS``), row 0 at the top."""
    return env.sim.render(camera_name=CAMERAS[camera], width=size, height=size)[::-1].copy()


def camera_parameters(env, size: int) -> Dict[str, dict]:
    """Per LIBERO camera key: intrinsics ``K`` (3x3, pixels of the upright ``size`` image), ``camera_to_world``
    (4x4, OpenCV axes: x right, y down, z forward) and ``world_to_pixel`` (3x4: homogeneous world point ->
    homogeneous upright pixel (u = column, v = row)). The wrist camera moves; its extrinsics are those at reset."""
    from robosuite.utils import camera_utils

    params = {}
    for key, name in CAMERAS.items():
        K = camera_utils.get_camera_intrinsic_matrix(env.sim, name, size, size)
        cam_to_world = camera_utils.get_camera_extrinsic_matrix(env.sim, name)
        world_to_pixel = K @ np.linalg.inv(cam_to_world)[:3]
        params[key] = camera_record(K, world_to_pixel, key == "eye_in_hand_rgb", cam_to_world)
    return params
