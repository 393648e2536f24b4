"""What one simulated frame costs to render, and what in the scene costs it: milliseconds per agent-view frame at
each ``--sizes`` (square, pixels), and at the first size with each MuJoCo geom group hidden in turn, beside each
group's triangle count. Rendering is most of ``simulate``'s time (``kw.simulation.simulate``); this says whether a
smaller image or a lighter scene would make it cheaper. One process, one GL context (``MUJOCO_GL``, default egl):

    MUJOCO_GL=egl python benchmarks/render_cost.py [--sizes 128 64] [--frames 100] [--mesh-detail 0.2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kw.simulation import scene
from kw.simulation.config import SimulateConfig


def ms_per_frame(env, size: int, frames: int) -> float:
    scene.render_upright(env, "agentview_rgb", size)  # warm up (buffers, first upload)
    began = time.perf_counter()
    for _ in range(frames):
        scene.render_upright(env, "agentview_rgb", size)
    return (time.perf_counter() - began) / frames * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 64])
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument(
        "--mesh-detail",
        type=float,
        default=SimulateConfig.mesh_detail,
        help="share of the visual meshes' triangles kept (simulate.mesh_detail; 1 = robosuite's)",
    )
    args = parser.parse_args()
    env = scene.make_env(max(args.sizes), args.mesh_detail)
    env.reset()
    for size in args.sizes:
        print(f"{size} px, mesh_detail {args.mesh_detail}: {ms_per_frame(env, size, args.frames):.1f} ms a frame")
    model = env.sim.model
    meshes = model.geom_type == 7  # mjGEOM_MESH
    faces = np.where(meshes, model.mesh_facenum[np.maximum(model.geom_dataid, 0)], 0)
    shown = env.sim._render_context_offscreen.vopt.geomgroup  # robosuite's context: no public accessor
    for group in np.flatnonzero(shown):
        shown[group] = 0
        cost = ms_per_frame(env, args.sizes[0], args.frames)
        shown[group] = 1
        in_group = model.geom_group == group
        print(
            f"{args.sizes[0]} px without geom group {group} ({int(in_group.sum())} geoms, "
            f"{int(faces[in_group].sum())} mesh triangles): {cost:.1f} ms a frame"
        )


if __name__ == "__main__":
    main()
