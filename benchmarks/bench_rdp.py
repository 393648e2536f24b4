"""Benchmark kw.keyframes.rdp against PyPI `rdp` (pip install .[bench]); prints measured figures, asserts agreement.

    python benchmarks/bench_rdp.py [--episodes 5000] [--compare 1000]

1. Agreement: on 3-D random walks with the un-normalised criterion and line distance (what `rdp` computes),
   the kept masks must be identical, episode by episode.
2. Speed: `rdp` (per episode, its iterative algorithm) against `rdp_mask` (whole batch) on the same input;
   then the pipeline's own call, `select_rdp` (normalised, segment distance, exact K) on 5,000 81-frame episodes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from kw.keyframes.rdp import keyframe_count, rdp_mask, select_rdp


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5000)
    parser.add_argument("--compare", type=int, default=1000, help="episodes compared against `rdp`")
    parser.add_argument("--frames", type=int, default=81)
    args = parser.parse_args()
    from rdp import rdp  # the PyPI package: 2-D/3-D, one trajectory per call

    rng = np.random.default_rng(0)
    walks = np.cumsum(rng.normal(size=(args.compare, args.frames, 3)), axis=1)
    eps = 2.0
    t0 = time.perf_counter()
    theirs = np.stack([rdp(w, epsilon=eps, algo="iter", return_mask=True) for w in walks])
    t_theirs = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = rdp_mask(walks, eps, normalise=False, metric="line")
    t_ours = time.perf_counter() - t0
    disagree = int((theirs != ours).any(axis=1).sum())
    print(
        f"agreement with rdp on {args.compare} 3-D episodes (eps={eps}, un-normalised, line distance): "
        f"{args.compare - disagree}/{args.compare} identical, mean kept {ours.sum(1).mean():.1f}"
    )
    print(
        f"rdp: {t_theirs * 1000 / args.compare * 1000:.1f} ms per 1,000 episodes; kw.keyframes.rdp.rdp_mask: "
        f"{t_ours * 1000 / args.compare * 1000:.1f} ms per 1,000; ratio {t_theirs / t_ours:.0f}x"
    )
    states = np.cumsum(rng.normal(size=(args.episodes, args.frames, 5)), axis=1)
    for ratio in (0.1, 0.2, 0.4):
        k = keyframe_count(ratio, args.frames)
        t0 = time.perf_counter()
        sel = select_rdp(states, k)
        dt = time.perf_counter() - t0
        print(
            f"select_rdp K={k} on {args.episodes} x {args.frames} x 5: {dt:.3f} s "
            f"({dt * 1000 / args.episodes * 1000:.0f} ms per 1,000 episodes), exact {sel.exact.mean():.1%}"
        )
    if disagree:
        raise SystemExit(f"{disagree} episodes disagree with rdp")


if __name__ == "__main__":
    main()
