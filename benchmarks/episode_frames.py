"""Frames of a trained run's episodes, row above row, to look at what the world model draws: for each chosen episode
the ground truth, then each requested row of the rollout file, at the same frame numbers.

    python benchmarks/episode_frames.py --instruction "pick up the blue cube and place it on the black plate" \
        --suite libero_90_heldin --rows keyworld vae --out docs/assets/seen_tasks_truth_keyworld_vae.png

Reads ``data/prepared/eval.h5`` and ``data/rollout/rollout.h5`` (run ``dvc repro`` first). Frames are labelled with
their numbers (0 is the given frame); one sheet row per (episode, row), in that order.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import h5py
import numpy as np

from kw.data.prepared_split import PreparedDataset
from kw.visual.sheets import contact_sheet


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--instruction", required=True, help="the episodes' instruction, exactly")
    parser.add_argument("--suite", default="libero_90_heldin")
    parser.add_argument("--rows", nargs="+", default=["keyworld", "vae"], help="rollout rows under the truth")
    parser.add_argument("--episodes", type=int, default=3, help="how many of the matching episodes (file order)")
    parser.add_argument("--frames", type=int, nargs="+", default=[0, 10, 20, 30, 40, 50, 60, 70, 80])
    parser.add_argument("--prepared", type=Path, default=Path("data/prepared/eval.h5"))
    parser.add_argument("--rollout", type=Path, default=Path("data/rollout/rollout.h5"))
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    with PreparedDataset(args.prepared) as ds, h5py.File(args.rollout, "r") as ro:
        suites, instructions = ds.column("suite"), ds.column("instruction")
        index = {int(e): i for i, e in enumerate(ro["episode"][()])}
        chosen = [e for e in index if suites[e] == args.suite and instructions[e] == args.instruction]
        if not chosen:
            raise SystemExit(f"{args.rollout}: no {args.suite} episode of {args.instruction!r}")
        videos = []  # (F, H, W, 3) each: the truth, then each row, per episode
        for e in chosen[: args.episodes]:
            videos += [ds.frames(e)] + [ro[row][index[e]] for row in args.rows]
    sheet = np.vstack([contact_sheet(video, [args.frames]) for video in videos])  # labels: frame numbers
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    print(f"wrote {args.out}: episodes {chosen[: args.episodes]}, rows truth + {' + '.join(args.rows)}")


if __name__ == "__main__":
    main()
