import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from kw.keyframes.rdp import keyframe_count, rdp_mask, rdp_tree, select_rdp, select_uniform


def seg_dist(p, a, b):
    ab = b - a
    l2 = ab @ ab
    t = 0.0 if l2 == 0 else float(np.clip((p - a) @ ab / l2, 0, 1))
    return float(np.linalg.norm(p - (a + t * ab)))


def reference_rdp(s, eps, lo=0, hi=None, ratios=None):
    """Textbook recursion of the paper's criterion, with the module's documented conventions; the chord ratios it
    compares with ``eps`` are appended to ``ratios`` when given."""
    hi = len(s) - 1 if hi is None else hi
    if hi - lo < 2:
        return {lo, hi}
    d = np.array([seg_dist(s[i], s[lo], s[hi]) for i in range(lo + 1, hi)])
    length = float(np.linalg.norm(s[hi] - s[lo]))
    tol = 1e-9 * max(length, d.max())
    cands = [lo + 1 + j for j in np.flatnonzero(d >= d.max() - tol)]
    i = min(cands, key=lambda i: (abs(2 * i - lo - hi), 2 * i > lo + hi))
    dmax = 0.0 if d.max() <= 1e-9 * length else d.max()
    r = dmax / length if length > 0 else (np.inf if dmax > 0 else 0.0)
    if ratios is not None:
        ratios.append(r)
    if r >= eps:
        return reference_rdp(s, eps, lo, i, ratios) | reference_rdp(s, eps, i, hi, ratios)
    return {lo, hi}


def trajectories():
    n = st.integers(2, 40)
    d = st.integers(1, 6)
    kind = st.sampled_from(["noisy", "constant", "line", "loop", "steps"])
    return st.tuples(kind, n, d, st.integers(0, 2**32 - 1)).map(lambda a: make(*a))


def make(kind, n, d, seed):
    rng = np.random.default_rng(seed)
    if kind == "noisy":
        return np.cumsum(rng.normal(size=(n, d)), axis=0)
    if kind == "constant":
        return np.tile(rng.normal(size=d), (n, 1))
    if kind == "line":
        return np.linspace(0, 1, n)[:, None] * rng.normal(size=d)
    if kind == "loop":
        t = np.linspace(0, 2 * np.pi, n)
        return np.stack([np.cos(t), np.sin(t)] + [0 * t] * (d - 1), axis=1)[:, : max(d, 2)]
    return np.repeat(rng.integers(0, 3, size=(n // 4 + 1, d)), 4, axis=0)[:n].astype(float)


@settings(max_examples=300, deadline=None)
@given(trajectories(), st.data())
def test_exact_k_endpoints_sorted_unique(s, data):
    n = len(s)
    k = data.draw(st.integers(2, n))
    sel = select_rdp(s[None], k)
    idx = sel.indices[0]
    assert len(idx) == k and idx[0] == 0 and idx[-1] == n - 1
    assert np.all(np.diff(idx) > 0)
    assert sel.gaps.sum() == n - 1
    if sel.exact[0]:
        assert rdp_mask(s, sel.eps[0]).nonzero()[0].tolist() == idx.tolist()


@settings(max_examples=200, deadline=None)
@given(trajectories(), st.floats(1e-3, 3.0))
def test_matches_bruteforce_reference(s, eps):
    ratios = []
    expected = sorted(reference_rdp(s, eps, ratios=ratios))
    # a ratio equal to eps up to rounding (e.g. a point exactly half a chord away, eps=0.5) may fall either way
    assume(all(abs(r - eps) > 1e-9 * max(1.0, eps) for r in ratios))
    assert expected == rdp_mask(s, eps).nonzero()[0].tolist()


@settings(max_examples=200, deadline=None)
@given(trajectories(), st.floats(1e-4, 2.0), st.floats(1e-4, 2.0))
def test_count_never_grows_with_eps(s, e1, e2):
    lo, hi = sorted((e1, e2))
    small, large = rdp_mask(s, lo), rdp_mask(s, hi)
    assert large.sum() <= small.sum() and np.all(small[large])  # nested, in fact


@settings(max_examples=200, deadline=None)
@given(trajectories(), st.floats(1e-3, 2.0))
def test_dropped_points_within_eps_of_their_segment(s, eps):
    kept = rdp_mask(s, eps).nonzero()[0]
    for a, b in zip(kept[:-1], kept[1:]):
        length = np.linalg.norm(s[b] - s[a])
        for i in range(a + 1, b):
            d = seg_dist(s[i], s[a], s[b])
            assert (d <= 1e-9 * max(length, 1e-300)) or (length > 0 and d / length < eps)


def test_batch_equals_single():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(7, 30, 4)), axis=1)
    batch = select_rdp(x, 9)
    for e in range(7):
        one = select_rdp(x[e : e + 1], 9)
        np.testing.assert_array_equal(one.indices[0], batch.indices[e])
        assert one.eps[0] == batch.eps[e]


def test_zero_length_chord():
    # The robot goes out and comes back: the root chord has zero length, the turning point is kept at any eps.
    s = np.array([[0.0, 0], [1, 0], [2, 0], [1, 0], [0, 0]])
    tree = rdp_tree(s)
    assert tree.ratio[2] == np.inf and rdp_mask(s, 1e9).nonzero()[0].tolist() == [0, 2, 4]
    # Motionless: zero chord, no deviation: never split, and exact budgets spread evenly.
    still = np.zeros((9, 3))
    assert rdp_mask(still, 1e-6).nonzero()[0].tolist() == [0, 8]
    assert select_rdp(still[None], 5).indices[0].tolist() == [0, 2, 4, 6, 8]


def test_literal_corner():
    # An L-shaped path: the corner is the only turning point.
    s = np.array([[0.0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2], [3, 3]])
    sel = select_rdp(s[None], 3)
    assert sel.indices[0].tolist() == [0, 3, 6] and sel.exact[0]
    assert sel.eps[0] == pytest.approx(seg_dist(s[3], s[0], s[6]) / np.linalg.norm(s[6] - s[0]))
    line = np.linspace(0, 1, 81)[:, None] * np.ones(3)
    assert select_rdp(line[None], 9).indices[0].tolist() == list(range(0, 81, 10))


def test_segment_versus_line_distance():
    # (3, 1) projects past the chord (0,0)-(1,0): 1 from the line, sqrt(5) from the segment.
    s = np.array([[0.0, 0], [3, 1], [1, 0]])
    assert rdp_tree(s, normalise=False, metric="line").ratio[1] == pytest.approx(1.0)
    assert rdp_tree(s, normalise=False).ratio[1] == pytest.approx(np.sqrt(5))
    assert rdp_tree(s).ratio[1] == pytest.approx(np.sqrt(5))  # chord length 1


def test_budgets():
    assert [keyframe_count(r) for r in (0.1, 0.2, 0.4, 1.0)] == [9, 17, 33, 81]
    assert keyframe_count(0.05) == 9  # the smallest ratio that rounds to one latent frame's worth
    with pytest.raises(ValueError, match=r"keyframe_ratio=1e-09 keeps fewer than the smallest clip of 9 key frames"):
        keyframe_count(1e-9)
    assert [keyframe_count(r, multiple=1) for r in (0.1, 0.2, 1.0)] == [9, 17, 81]
    assert keyframe_count(0.25, multiple=4) == 21
    with pytest.raises(ValueError, match="keyframe_ratio=0"):
        keyframe_count(0)
    with pytest.raises(ValueError, match="frame_multiple=7"):
        keyframe_count(0.2, multiple=7)


def test_uniform():
    sel = select_uniform(3, 81, 9)
    assert sel.indices.shape == (3, 9) and sel.indices[0].tolist() == list(range(0, 81, 10))
    assert sel.gaps[0].tolist() == [10] * 8


def test_bad_input():
    with pytest.raises(ValueError, match="NaN or inf"):
        rdp_tree(np.array([[0.0], [np.nan], [1.0]]))
    with pytest.raises(ValueError, match="k=1"):
        select_rdp(np.zeros((1, 5, 2)), 1)
