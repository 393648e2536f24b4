"""What the judge saw in each episode of a rollout: which cubes each row moved, against the task's targets.

``object_accuracy`` says only right or wrong; this says how a row goes wrong (no cube moved, or the wrong one),
and for the target cube (the first, in two-step tasks) how far it went (pixels) and how much of it is left at the
end (its saturated pixels over the last frames, as a share of the first frame's): a cube carried but faded reads
as moved far with little left, or, once it falls under the judge's visibility share, as not moved at all.
It reads the rollout stage's output and runs ``kw.evaluation.judge`` on each row's video as ``evaluate`` does, for
the episodes of ``--suite`` (default: the seen-task suite). Run after ``dvc repro``:

    python benchmarks/judge_verdicts.py [--suite libero_90_heldin] [--rows keyworld task_mean retrieval]

Prints one line per episode (per row: the cubes moved; the target's displacement and end share) and, per row, the
count of correct, no-motion and wrong-object verdicts with the target's median end share, and how often the cube
that most left its place in the given first frame (the least of its pixels there at the end) is the target: a
model that picks the right cube but does not draw it carried scores there and not in the verdicts.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

from kw.data.prepared_split import PreparedDataset
from kw.evaluation.evaluate import judge_inputs
from kw.errors import InputError
from kw.evaluation.judge import END_FRAMES, colour_masks, judge, places, reference_colours
from kw.io import open_h5


def outcome(moved: list, targets: list) -> str:
    """``correct`` (exactly the targets moved), ``no motion`` (nothing moved) or ``wrong object``."""
    if sorted(moved) == sorted(targets):
        return "correct"
    return "no motion" if not moved else "wrong object"


def end_share(video, cubes: list, start_pixels, target: str) -> float:
    """The target cube's saturated pixels over the last ``END_FRAMES`` frames, as a share of the first frame's."""
    masks = colour_masks(video, reference_colours(video[0], cubes, start_pixels))[..., cubes.index(target)]
    counts = masks.sum(axis=(1, 2))
    return float(counts[-END_FRAMES:].mean() / max(counts[0], 1))


def most_vacated(video, first_frame, cubes: list, start_pixels) -> str:
    """The cube whose place in ``first_frame`` holds the least of its footprint at the end of ``video``."""
    colours = reference_colours(first_frame, cubes, start_pixels)
    _, discs, footprints = places(first_frame, colours, start_pixels)
    masks = colour_masks(video[-END_FRAMES:], colours)
    left = [np.median((masks[..., o] & discs[o]).sum(axis=(1, 2))) / max(footprints[o], 1) for o in range(len(cubes))]
    return cubes[int(np.argmin(left))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollout", type=Path, default=Path("data/rollout/rollout.h5"))
    parser.add_argument("--prepared", type=Path, default=Path("data/prepared/eval.h5"))
    parser.add_argument("--raw", type=Path, default=Path("data/raw"))
    parser.add_argument("--suite", default="libero_90_heldin")
    parser.add_argument("--rows", nargs="+", default=["keyworld", "task_mean", "retrieval"])
    args = parser.parse_args()
    tally = {row: Counter() for row in args.rows}
    picked = Counter()
    shares = {row: [] for row in args.rows}
    with open_h5(args.rollout, "rollout", keys=("episode", *args.rows)) as ro, PreparedDataset(args.prepared) as ds:
        for i, e in enumerate(ro["episode"][()]):
            ep = ds[int(e)]
            if ep.suite != args.suite:
                continue
            inputs = judge_inputs(args.raw, ep.source, ep.demo, ep.steps, ep.frames.shape[1:3])
            if inputs is None:
                raise SystemExit(f"{args.raw}: episode {int(e)} has no judge inputs (object positions, cameras)")
            cells = []
            for row in args.rows:
                if row == "task_mean" and not ro["task_mean_valid"][i]:
                    cells.append(f"{row}: -")
                    continue
                video, cubes, target = ro[row][i], list(inputs["cubes"]), inputs["targets"][0]
                verdict = judge(video, cubes, inputs["start"], inputs["targets"], inputs["dest"], ep.frames[0])
                tally[row][outcome(verdict.moved, list(inputs["targets"]))] += 1
                share = end_share(video, cubes, inputs["start"], target)
                shares[row].append(share)
                picked[row] += most_vacated(video, ep.frames[0], cubes, inputs["start"]) == target
                cells.append(
                    f"{row}: {','.join(verdict.moved) or '-'} ({verdict.displacement[target]:.0f} px, {share:.0%} left)"
                )
            print(
                f"{int(e):4d}  {ep.instruction[:48]:48s}  target {','.join(inputs['targets'])}  |  "
                + "  |  ".join(cells)
            )
    print()
    for row, counts in tally.items():
        median = f"{np.median(shares[row]):.0%}" if shares[row] else "-"
        print(
            f"{row}: "
            + ", ".join(f"{k} {counts[k]}" for k in ("correct", "no motion", "wrong object"))
            + f"; the target's median end share {median}; the most vacated place is the target's in "
            f"{picked[row]} of {len(shares[row])}"
        )


if __name__ == "__main__":
    try:
        main()
    except InputError as err:  # a missing file or row: its one line, not a traceback
        raise SystemExit(f"judge_verdicts: {err}") from None
