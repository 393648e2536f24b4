"""Lighter visual meshes for the CPU renderer: the robot's look at a fraction of its triangles.

robosuite's Panda draws with about 168k triangles, almost all in its visual meshes, and on llvmpipe the
triangles, not the pixels, are the cost of a 128x128 frame (measured: 16 ms a frame, 3.7 ms with no meshes
drawn). :func:`decimate_visual_meshes` replaces each *visual-only* mesh asset (every geom using it has
``contype = conaffinity = 0``) by an inline quadric-decimated copy (``fast_simplification``), so:

- collision meshes, masses and inertias are untouched: the physics is bit-for-bit the same (tested);
- the decimated copy is in the asset's own frame (MuJoCo's compiled vertices are re-centred on the mesh's
  inertial frame; ``mesh_pos``/``mesh_quat`` map them back), so every geom keeps its placement;
- the result depends only on the meshes and ``keep`` (the decimation is deterministic).

Conventions: vertices in metres in the asset frame after its ``scale``; faces ``(F, 3)`` vertex indices.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

MIN_FACES = 400  # meshes at or below this are kept whole (a few hundred faces cost nothing; fewer lose volume)


@dataclass(frozen=True)
class MeshCounts:
    """Triangles of the visual-only meshes before and after, and how many meshes were decimated."""

    faces_before: int
    faces_after: int
    meshes: int


def weld(vertices: np.ndarray, faces: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Merge vertices at the same position (OBJ files repeat them along normal and texture seams, which splits a
    surface into pieces that decimate apart and tear) and drop the faces that become degenerate.

    ``vertices`` ``(V, 3)``, ``faces`` ``(F, 3)``; returns ``(V', 3) float64`` (first-seen order) and ``(F', 3)
    int64``."""
    vertices = np.asarray(vertices, np.float64)
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)  # keep the vertices in the order they first appear
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    merged = rank[inverse.ravel()][np.asarray(faces, np.int64)]
    keep = (merged[:, 0] != merged[:, 1]) & (merged[:, 1] != merged[:, 2]) & (merged[:, 0] != merged[:, 2])
    return vertices[np.sort(first)], merged[keep]


def decimate(vertices: np.ndarray, faces: np.ndarray, keep: float) -> Tuple[np.ndarray, np.ndarray]:
    """The welded mesh (:func:`weld`), quadric-decimated to ``ceil(keep * F)`` faces (at least ``MIN_FACES``).

    ``vertices`` ``(V, 3) float``, ``faces`` ``(F, 3) int``; returns ``(V', 3) float64`` and ``(F', 3) int64``,
    the inputs unchanged when ``F <= MIN_FACES`` or ``keep >= 1``."""
    import fast_simplification

    target = max(MIN_FACES, math.ceil(keep * len(faces)))
    if keep >= 1 or len(faces) <= target:
        return np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    welded_vertices, welded_faces = weld(vertices, faces)
    return fast_simplification.simplify(welded_vertices, welded_faces.astype(np.int32), target_count=target)


def _asset_frame(vertices: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Compiled (re-centred) mesh vertices ``(V, 3)`` back in the asset frame: ``R(quat) v + pos``."""
    import mujoco

    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, np.asarray(quat, np.float64))
    return np.asarray(vertices, np.float64) @ rotation.reshape(3, 3).T + pos


def visual_only_meshes(model) -> List[int]:
    """Ids of the mesh assets of a compiled ``mujoco.MjModel`` that only non-colliding geoms use."""
    import mujoco

    users: Dict[int, List[bool]] = {}
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            users.setdefault(int(model.geom_dataid[g]), []).append(
                model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
            )
    return sorted(mesh for mesh, visual in users.items() if all(visual))


def decimate_visual_meshes(root: ET.Element, keep: float) -> MeshCounts:
    """Rewrite ``root`` (a whole MJCF model, mesh files at absolute paths, as robosuite builds it) in place: each
    visual-only mesh over ``MIN_FACES`` faces becomes inline ``vertex``/``face`` data with ``keep`` of its faces."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    elements = {e.get("name"): e for e in root.iter("mesh") if e.get("name")}
    before = after = changed = 0
    for mesh in visual_only_meshes(model):
        start, count = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        v_start, v_count = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        faces = model.mesh_face[start : start + count]
        vertices, faces_out = decimate(model.mesh_vert[v_start : v_start + v_count], faces, keep)
        before, after = before + count, after + len(faces_out)
        if len(faces_out) == count:
            continue
        element = elements[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MESH, mesh)]
        for key in ("file", "scale", "refpos", "refquat"):  # the inline copy is already scaled and placed
            element.attrib.pop(key, None)
        placed = _asset_frame(vertices, model.mesh_pos[mesh], model.mesh_quat[mesh])
        element.set("vertex", " ".join(f"{x:.9g}" for x in placed.ravel()))
        element.set("face", " ".join(str(int(i)) for i in faces_out.ravel()))
        changed += 1
    return MeshCounts(int(before), int(after), changed)
