import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from kw.data.cameras import upright
from kw.data.episodes import noop_keep_mask, resample_indices, resize_frames


def noop_reference(actions, threshold=1e-4):
    """OpenVLA's loop: compare with the previous *kept* action; before any is kept, drop motionless steps."""
    keep, prev = [], None
    for a in actions:
        still = np.linalg.norm(a[:-1]) < threshold
        noop = still if prev is None else (still and a[-1] == prev[-1])
        keep.append(not noop)
        if not noop:
            prev = a
    return np.array(keep, dtype=bool)


def test_noop_literal():
    a = np.zeros((9, 7))
    a[:, 6] = -1
    a[3:5, 0] = 0.3  # steps 3, 4 move
    a[6:, 6] = 1  # step 6 closes the gripper (one change), 7, 8 hold still
    a[8, 2] = 1e-5  # below the threshold: still a no-op
    assert noop_keep_mask(a).nonzero()[0].tolist() == [3, 4, 6]


def test_noop_all_still():
    assert not noop_keep_mask(np.zeros((5, 7))).any()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.sampled_from([-1.0, 1.0])), min_size=1, max_size=40))
def test_noop_matches_reference_loop(steps):
    a = np.zeros((len(steps), 7))
    for t, (moving, grip) in enumerate(steps):
        a[t, 1] = 0.2 if moving else 0.0
        a[t, 6] = grip
    np.testing.assert_array_equal(noop_keep_mask(a), noop_reference(a))


def test_noop_rejects_bad_shape():
    with pytest.raises(ValueError, match="actions must be"):
        noop_keep_mask(np.zeros(7))


def test_upright_rot180_asymmetric_pattern():
    stored = np.zeros((1, 4, 6, 3), np.uint8)
    stored[0, 3, 5] = 255  # bottom-right as stored ...
    stored[0, 3, 4, 0] = 7
    out = upright(stored, "rot180")
    assert out[0, 0, 0].tolist() == [255, 255, 255]  # ... is top-left upright
    assert out[0, 0, 1].tolist() == [7, 0, 0]
    assert upright(stored, "vflip")[0, 0, 5].tolist() == [255, 255, 255]
    assert np.array_equal(upright(stored, "none"), stored)
    with pytest.raises(ValueError):
        upright(stored, "hflip")


@settings(max_examples=30, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(1, 3), st.integers(1, 9), st.integers(1, 9), st.just(3))))
def test_upright_equals_numpy_rotation(frames):
    np.testing.assert_array_equal(upright(frames, "rot180"), frames[:, ::-1, ::-1])
    np.testing.assert_array_equal(upright(upright(frames)), frames)


def test_resample_literal():
    assert resample_indices(5, 3).tolist() == [0, 2, 4]
    assert resample_indices(4, 3).tolist() == [0, 2, 3]  # 1.5 rounds half up
    assert resample_indices(81, 81).tolist() == list(range(81))
    assert resample_indices(161, 81).tolist() == list(range(0, 161, 2))


@given(st.integers(2, 500), st.integers(2, 120))
def test_resample_properties(steps, frames):
    idx = resample_indices(steps, frames)
    assert len(idx) == frames and idx[0] == 0 and idx[-1] == steps - 1
    assert np.all(np.diff(idx) >= 0)
    exact = np.arange(frames) * (steps - 1) / (frames - 1)
    assert np.all(np.abs(idx - exact) <= 0.5)
    if steps >= frames:
        assert np.all(np.diff(idx) > 0)


def test_resize_preserves_flat_blocks():
    f = np.zeros((2, 128, 128, 3), np.uint8)
    f[:, :64, :32] = 200
    out = resize_frames(f, 32, 48)
    assert out.shape == (2, 32, 48, 3) and out.dtype == np.uint8
    assert (out[:, :15, :11] == 200).all() and (out[:, 17:, 13:] == 0).all()
    assert resize_frames(f, 256, 256).shape == (2, 256, 256, 3)
