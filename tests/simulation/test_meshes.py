"""Visual-mesh decimation (kw.simulation.meshes): welding, the face budget, and an MJCF rewrite that changes what
is drawn and nothing the physics reads."""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
from hypothesis import given, settings, strategies as st

from kw.simulation.meshes import MIN_FACES, decimate, decimate_visual_meshes, weld


def uv_sphere(rings: int, segments: int, radius: float = 0.05, split_seams: bool = False):
    """A closed UV sphere ``(V, 3)``, ``(F, 3)`` (outward winding). ``split_seams`` gives every face its own three
    vertices, as an OBJ exported with per-face normals is read."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack(
        [
            np.outer(np.sin(theta), np.cos(phi)),
            np.outer(np.sin(theta), np.sin(phi)),
            np.repeat(np.cos(theta)[:, None], segments, 1),
        ],
        -1,
    ).reshape(-1, 3)
    vertices = np.concatenate([[[0, 0, 1]], ring, [[0, 0, -1]]]) * radius
    faces = []
    for s in range(segments):
        n = (s + 1) % segments
        faces.append([0, 1 + s, 1 + n])
        for r in range(rings - 2):
            a, b = 1 + r * segments + s, 1 + r * segments + n
            faces += [[a, a + segments, b], [b, a + segments, b + segments]]
        last = 1 + (rings - 2) * segments
        faces.append([len(vertices) - 1, last + n, last + s])
    faces = np.asarray(faces)
    if split_seams:
        return vertices[faces.ravel()], np.arange(faces.size).reshape(-1, 3)
    return vertices, faces


def test_weld_merges_repeated_positions_in_first_seen_order_and_drops_degenerate_faces():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [1, 0, 0]], float)
    faces = np.array([[0, 1, 2], [3, 4, 5], [1, 3, 6]])  # the last one collapses to a point once welded
    welded, welded_faces = weld(vertices, faces)
    assert welded.tolist() == [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    assert welded_faces.tolist() == [[0, 1, 2], [1, 3, 2]]


@settings(max_examples=20, deadline=None)
@given(rings=st.integers(12, 40), segments=st.integers(12, 40), keep=st.floats(0.05, 0.9))
def test_decimate_meets_the_face_budget_and_stays_on_the_surface(rings, segments, keep):
    vertices, faces = uv_sphere(rings, segments, split_seams=True)
    out_vertices, out_faces = decimate(vertices, faces, keep)
    target = max(MIN_FACES, int(np.ceil(keep * len(faces))))
    if len(faces) <= target:
        assert len(out_faces) == len(faces)
        return
    assert len(out_faces) <= target + 2  # an edge collapse removes two faces at a time
    assert out_faces.min() >= 0 and out_faces.max() < len(out_vertices)
    radius = np.linalg.norm(out_vertices, axis=1)
    assert np.all(np.abs(radius - 0.05) < 0.05 * 0.1)  # quadric collapses keep vertices near the surface
    # one closed surface, not the input's separate triangles decimated apart: (almost) every edge has two faces
    edges = np.sort(out_faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, uses = np.unique(edges, axis=0, return_counts=True)
    assert np.mean(uses == 1) < 0.01


def test_decimate_keeps_small_meshes_and_keep_one_whole():
    vertices, faces = uv_sphere(10, 12)
    assert len(faces) <= MIN_FACES
    assert decimate(vertices, faces, 0.1)[1].shape == faces.shape
    big_vertices, big_faces = uv_sphere(30, 30)
    kept_vertices, kept_faces = decimate(big_vertices, big_faces, 1.0)
    assert np.array_equal(kept_faces, big_faces) and np.array_equal(kept_vertices, big_vertices)


ELLIPSOID_RADII = np.array([0.05, 0.03, 0.02])
ASSET_TURN = np.array([[0.0, -1.0, 0.0], [0.6, 0.0, -0.8], [0.8, 0.0, 0.6]])  # a rotation (orthonormal, det 1)
ASSET_SHIFT = np.array([0.03, -0.01, 0.02])


def ellipsoid_asset():
    """An off-centre, turned ellipsoid (the asset's vertices are not in its inertial frame, so MuJoCo re-centres
    and turns them on compile), with split seams as an OBJ's."""
    vertices, faces = uv_sphere(40, 40, radius=1.0, split_seams=True)
    return (vertices * ELLIPSOID_RADII) @ ASSET_TURN.T + ASSET_SHIFT, faces


def _mjcf(vertices: np.ndarray, faces: np.ndarray) -> ET.Element:
    """A free body with an explicit inertial, one colliding and one visual-only geom of the same mesh (two
    assets), the visual one scaled, offset and turned; and a second body whose visual mesh is too small to
    decimate."""
    v = " ".join(f"{x:.9g}" for x in vertices.ravel())
    f = " ".join(str(i) for i in faces.ravel())
    small_v, small_f = uv_sphere(6, 8)
    return ET.fromstring(f"""
<mujoco><asset>
  <mesh name="collide" vertex="{v}" face="{f}"/>
  <mesh name="look" vertex="{v}" face="{f}" scale="2 2 2"/>
  <mesh name="small" vertex="{" ".join(map(str, small_v.ravel()))}" face="{" ".join(map(str, small_f.ravel()))}"/>
</asset><worldbody>
  <body name="ball" pos="0 0 1"><freejoint/><inertial pos="0 0 0" mass="1" diaginertia="0.001 0.001 0.001"/>
    <geom name="collide" type="mesh" mesh="collide"/>
    <geom name="look" type="mesh" mesh="look" contype="0" conaffinity="0" pos="0.1 0 0" euler="0.3 0.2 0.1"/>
  </body>
  <body name="other" pos="1 0 1"><inertial pos="0 0 0" mass="1" diaginertia="0.001 0.001 0.001"/>
    <geom name="small" type="mesh" mesh="small" contype="0" conaffinity="0"/></body>
  <geom name="floor" type="plane" size="2 2 0.1"/>
</worldbody></mujoco>""")


def _world_vertices(model, data, geom: str) -> np.ndarray:
    """A mesh geom's vertices in the world frame ``(V, 3)`` metres."""
    g = model.geom(geom)
    mesh = g.dataid[0]
    local = model.mesh_vert[model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh] + model.mesh_vertnum[mesh]]
    return local @ data.geom_xmat[g.id].reshape(3, 3).T + data.geom_xpos[g.id]


def _rigid_fit(source: np.ndarray, target: np.ndarray):
    """Rotation ``R`` and shift ``t`` with ``target ~ source @ R.T + t`` (Kabsch), both ``(N, 3)``."""
    s_mean, t_mean = source.mean(0), target.mean(0)
    u, _, vt = np.linalg.svd((target - t_mean).T @ (source - s_mean))
    rotation = u @ np.diag([1, 1, np.linalg.det(u @ vt)]) @ vt
    return rotation, t_mean - s_mean @ rotation.T


def test_rewrite_decimates_only_visual_meshes_and_leaves_the_physics_bit_for_bit():
    vertices, faces = ellipsoid_asset()
    original, rewritten = _mjcf(vertices, faces), _mjcf(vertices, faces)
    counts = decimate_visual_meshes(rewritten, 0.2)
    assert counts.meshes == 1 and counts.faces_after < 0.25 * len(faces) + MIN_FACES
    for name in ("collide", "small"):
        assert rewritten.find(f".//mesh[@name='{name}']").get("face") == original.find(f".//mesh[@name='{name}']").get(
            "face"
        )
    assert rewritten.find(".//mesh[@name='look']").get("scale") is None  # the inline copy is already scaled

    runs = []
    for root in (original, rewritten):
        model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        look = _world_vertices(model, data, "look")
        for _ in range(300):  # the body falls and rolls on the floor
            mujoco.mj_step(model, data)
        runs.append((model, data.qpos.copy(), look))
    (model_a, qpos_a, look_a), (model_b, qpos_b, look_b) = runs
    assert np.array_equal(qpos_a, qpos_b) and np.array_equal(model_a.body_mass, model_b.body_mass)
    assert np.array_equal(model_a.body_inertia, model_b.body_inertia)
    assert (
        model_b.mesh_facenum[model_b.mesh("look").id]
        == counts.faces_after - model_b.mesh_facenum[model_b.mesh("small").id]
    )
    # Drawn where it was: mapped back with the original's own asset -> world pose, every decimated vertex lies on
    # the ellipsoid (its implicit function within a few percent of 1).
    rotation, shift = _rigid_fit(2 * vertices, look_a)
    assert np.allclose(2 * vertices @ rotation.T + shift, look_a, atol=1e-6)
    in_asset = (look_b - shift) @ rotation / 2
    in_ellipsoid = (in_asset - ASSET_SHIFT) @ ASSET_TURN / ELLIPSOID_RADII
    assert np.all(np.abs(np.linalg.norm(in_ellipsoid, axis=1) - 1) < 0.05)
