"""Camera conventions: one upright, one projection, one camera record for every source."""

import json

import numpy as np
from hypothesis import given, settings, strategies as st

from kw.data.cameras import camera_record, project, upright
from kw.simulation.procedural import camera_parameters


def test_projection_rescales_to_the_video_size():
    world_to_pixel = np.array([[100.0, 0, 0, 64], [0, -100.0, 0, 64], [0, 0, 0, 1]])  # affine camera, 128x128
    uv = project(world_to_pixel, np.array([[0.1, 0.2, 0.0]]), (128, 128), (64, 64))
    assert np.allclose(uv, [[(64 + 10) / 2, (64 - 20) / 2]])
    assert np.allclose(project(world_to_pixel, np.array([0.1, 0.2, 0.0])), [74, 44])  # no rescale: camera pixels


def test_perspective_projection_divides_by_depth():
    K = np.array([[50.0, 0, 32], [0, 50.0, 32], [0, 0, 1]])
    world_to_pixel = K @ np.eye(4)[:3]  # camera at the origin looking down +z
    assert np.allclose(
        project(world_to_pixel, np.array([[0.2, -0.1, 2.0], [0.0, 0.0, 1.0]])), [[32 + 5, 32 - 2.5], [32, 32]]
    )


@given(st.integers(1, 4), st.integers(2, 9), st.integers(2, 9), st.integers(0, 2**31))
@settings(max_examples=20, deadline=None)
def test_upright_rot180_is_its_own_inverse_and_matches_reversed_axes(t, h, w, seed):
    frames = np.random.default_rng(seed).integers(0, 256, (t, h, w, 3), dtype=np.uint8)
    turned = upright(frames)
    assert np.array_equal(turned, frames[:, ::-1, ::-1]) and np.array_equal(upright(turned), frames)
    assert np.array_equal(upright(frames, "vflip"), frames[:, ::-1]) and np.array_equal(upright(frames, "none"), frames)


def test_camera_records_are_json_and_the_procedural_camera_projects_the_table_centre():
    record = camera_parameters(64)
    assert set(record) == {"K", "world_to_pixel", "moving"} and record["moving"] is False
    assert json.loads(json.dumps(record)) == record
    u, v = project(np.array(record["world_to_pixel"]), np.zeros(3))
    assert (u, v) == (32.0, 0.72 * 64)
    full = camera_record(np.eye(3), np.eye(4)[:3], True, np.eye(4))
    assert list(full) == ["K", "camera_to_world", "world_to_pixel", "moving"]
