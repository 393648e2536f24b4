"""Key-frame selection: Ramer-Douglas-Peucker on N-dimensional robot-state trajectories, exact budgets, Uniform.

Conventions: a trajectory is ``(N, D) float64`` (frames x state dimensions), a batch ``(E, N, D)``; frames are
indexed from 0; key-frame index lists are sorted, unique, and always contain 0 and N - 1.

The paper's criterion (section 3.2): a segment ``s_a..s_b`` is split at ``i* = argmax_i d(s_i, [s_a, s_b])``
(distance to the *segment*) while ``d(s_i*) / ||s_b - s_a|| >= eps``. Conventions where the formula is silent:

* **zero-length chord** (``||s_b - s_a|| == 0``: the robot came back to where the segment started): the ratio is
  ``+inf`` when any interior point deviates (the farthest point is a turning point, always kept) and ``0`` when
  none does (a motionless stretch, never split).
* **argmax ties** (several points equally far, e.g. all on the chord): the one nearest the segment's middle,
  then the lower index, so flat stretches split evenly instead of peeling off one frame at a time.

The split tree does not depend on eps, only the decision to split does, so one pass builds the whole tree and
records for every split point the threshold ``v`` at which it appears: the minimum ratio along its path from
the root. RDP at ``eps`` keeps exactly ``{0, N-1} U {i : v_i >= eps}``; the kept count is a step function of
eps, and "binary search on eps" is done exactly by sorting ``v``. Where no eps keeps exactly K frames (several
points share one ``v``: a child whose ratio exceeds its parent's appears with it), the tie-break is
deterministic: order by (``v`` descending, tree depth ascending, own ratio descending, index ascending) and
take the first ``K - 2``; parents precede children in this order, so the selection is a valid RDP subtree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kw.data.episodes import resample_indices
from kw.keyframes.selection import Selection

_TIE_TOL = 1e-9  # distances within this fraction of the segment's scale count as equal (float noise)


@dataclass
class RdpTree:
    """Per-point results of the full split tree of a batch, each ``(E, N)``; endpoints have ``v = +inf``."""

    v: np.ndarray  # float64: largest eps at which RDP keeps the point (min ratio on its root path)
    ratio: np.ndarray  # float64: the point's own split criterion
    depth: np.ndarray  # int64: depth of the split in the tree (root split = 0; endpoints -1)


def rdp_tree(points: np.ndarray, normalise: bool = True, metric: str = "segment") -> RdpTree:
    """Build the full RDP split tree of a batch of trajectories, vectorised across episodes.

    The segments of one tree level partition each trajectory, so a level costs one pass over ``(E, N, D)``:
    every non-key point is measured against the segment between its neighbouring key points, and per-segment
    maxima are reductions over contiguous runs. A level splits every segment that has an interior point.

    Args:
        points: ``(E, N, D)`` or ``(N, D)`` float, N >= 2, finite.
        normalise: divide each split's distance by its chord length (the paper's criterion); False gives
            classical RDP (absolute distance).
        metric: ``segment`` (the paper) or ``line`` (distance to the infinite line, as classical RDP codes use).
    """
    if metric not in ("segment", "line"):
        raise ValueError(f"metric {metric!r}: expected segment or line")
    pts = np.asarray(points, dtype=np.float64)
    single = pts.ndim == 2
    if single:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[1] < 2:
        raise ValueError(f"points must be (E, N, D) or (N, D) with N >= 2, got {np.shape(points)}")
    if not np.isfinite(pts).all():
        raise ValueError("points contain NaN or inf")
    e, n, _ = pts.shape
    v = np.full((e, n), np.inf)
    ratio = np.full((e, n), np.inf)
    depth = np.full((e, n), -1, dtype=np.int64)
    is_key = np.zeros((e, n), bool)
    is_key[:, [0, n - 1]] = True
    idx = np.arange(n)
    while not is_key.all():
        a = np.maximum.accumulate(np.where(is_key, idx, 0), axis=1)  # previous key point (self if key)
        b = np.minimum.accumulate(np.where(is_key, idx, n - 1)[:, ::-1], axis=1)[:, ::-1]  # next key point
        free_e, free_i = np.nonzero(~is_key)  # row-major: each segment's interior points are one contiguous run
        fa, fb = a[free_e, free_i], b[free_e, free_i]
        start, end, p = pts[free_e, fa], pts[free_e, fb], pts[free_e, free_i]
        chord, rel = end - start, p - start
        length2 = np.einsum("fd,fd->f", chord, chord)
        t = np.einsum("fd,fd->f", rel, chord) / np.where(length2 > 0, length2, 1.0)
        if metric == "segment":
            t = np.clip(t, 0.0, 1.0)
        t = np.where(length2 > 0, t, 0.0)  # zero chord: distance to the start point
        diff = rel - t[:, None] * chord
        d = np.sqrt(np.einsum("fd,fd->f", diff, diff))
        seg = free_e * n + fa
        first = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])  # run starts, one per segment
        dmax = np.maximum.reduceat(d, first)
        count = np.diff(np.r_[first, len(seg)])
        dmax_f = np.repeat(dmax, count)
        length = np.sqrt(length2[first])
        tol = _TIE_TOL * np.maximum(np.repeat(length, count), dmax_f)
        # Ties: nearest the middle, then the lower index: key 2|2i - a - b| + [i past the middle], unique per i.
        off = np.abs(2 * free_i - fa - fb)
        key = np.where(d >= dmax_f - tol, 2 * off + (2 * free_i > fa + fb), np.iinfo(np.int64).max)
        best = np.minimum.reduceat(key, first)
        pick = np.flatnonzero(key == np.repeat(best, count))
        se, si, sa, sb = free_e[pick], free_i[pick], fa[pick], fb[pick]
        dmax = np.where(dmax <= _TIE_TOL * length, 0.0, dmax)  # float noise off a straight chord is no deviation
        if normalise:
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(length > 0, dmax / np.where(length > 0, length, 1.0), np.where(dmax > 0, np.inf, 0.0))
        else:
            r = dmax
        # A segment's root-path minimum is the smaller v of its endpoints (the newer one, its parent split).
        v[se, si] = np.minimum(r, np.minimum(v[se, sa], v[se, sb]))
        ratio[se, si] = r
        depth[se, si] = np.maximum(depth[se, sa], depth[se, sb]) + 1
        is_key[se, si] = True
    return RdpTree(v=v[0], ratio=ratio[0], depth=depth[0]) if single else RdpTree(v=v, ratio=ratio, depth=depth)


def rdp_mask(points: np.ndarray, eps: float, normalise: bool = True, metric: str = "segment") -> np.ndarray:
    """Classical threshold RDP: ``(N,)`` or ``(E, N)`` bool, True for kept frames (endpoints always)."""
    return rdp_tree(points, normalise, metric).v >= eps


def select_rdp(points: np.ndarray, k: int, normalise: bool = True, metric: str = "segment") -> Selection:
    """Exactly ``k`` key frames per trajectory of ``points (E, N, D)`` by RDP with the deterministic tie-break.

    ``eps`` is the ``(k-2)``-th largest ``v``; for ``k = 2`` it is the smallest eps that keeps only the endpoints
    (just above the largest ``v``, +inf if that is infinite).
    """
    pts = np.asarray(points, dtype=np.float64)
    e, n = pts.shape[:2]
    if not 2 <= k <= n:
        raise ValueError(f"k={k}: must be in [2, {n}]")
    tree = rdp_tree(pts, normalise, metric)
    inner = slice(1, n - 1)
    v, r, depth = tree.v[:, inner], tree.ratio[:, inner], tree.depth[:, inner]
    pos = np.broadcast_to(np.arange(1, n - 1), v.shape)
    rows = np.broadcast_to(np.arange(e)[:, None], v.shape)
    order = np.lexsort((pos.ravel(), -r.ravel(), depth.ravel(), -v.ravel(), rows.ravel())).reshape(e, n - 2)
    order -= np.arange(e)[:, None] * (n - 2)  # flat positions -> positions within each row
    chosen = np.take_along_axis(pos, order[:, : k - 2], axis=1)
    indices = np.sort(np.concatenate([np.zeros((e, 1), np.int64), chosen, np.full((e, 1), n - 1)], axis=1), axis=1)
    if k > 2:
        eps = np.take_along_axis(v, order[:, k - 3 : k - 2], axis=1)[:, 0]
    else:
        top = v.max(axis=1) if n > 2 else np.full(e, -np.inf)
        eps = np.where(np.isfinite(top), np.nextafter(np.maximum(top, 0.0), np.inf), np.inf)
    exact = (v >= eps[:, None]).sum(axis=1) + 2 == k
    return Selection(indices=indices, eps=eps, exact=exact)


def select_uniform(num_episodes: int, num_frames: int, k: int) -> Selection:
    """The ablation: ``k`` evenly spaced frames including both ends, the same for every episode."""
    if not 2 <= k <= num_frames:
        raise ValueError(f"k={k}: must be in [2, {num_frames}]")
    idx = np.broadcast_to(resample_indices(num_frames, k), (num_episodes, k)).copy()
    return Selection(indices=idx, eps=np.full(num_episodes, np.nan), exact=np.ones(num_episodes, bool))


def keyframe_count(ratio: float, num_frames: int = 81, multiple: int = 8) -> int:
    """Key frames for a ``ratio`` of ``num_frames``: ``K = 1 + multiple * round(ratio * (F - 1) / multiple)``
    (halves up); a ratio that rounds to no step of ``multiple`` is a ValueError. ``multiple = 8`` makes
    ``(K - 1) % 8 == 0`` as CogVideoX1.5's VAE needs: 0.1 / 0.2 / 0.4 / 1.0 of 81 -> 9 / 17 / 33 / 81.
    ``multiple = 1`` gives ``round(ratio * (F-1)) + 1``.
    """
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"keyframe_ratio={ratio}: must be in (0, 1]")
    if multiple < 1 or (num_frames - 1) % multiple:
        raise ValueError(f"keyframes.frame_multiple={multiple}: must divide num_frames - 1 = {num_frames - 1}")
    steps = int(np.floor(ratio * (num_frames - 1) / multiple + 0.5))
    if steps < 1:  # the clip would silently hold another ratio's key frames
        raise ValueError(
            f"keyframe_ratio={ratio:g} keeps fewer than the smallest clip of {1 + multiple} key frames of "
            f"{num_frames}; use keyframe_ratio >= {multiple / 2 / (num_frames - 1):g}"
        )
    return 1 + multiple * steps
