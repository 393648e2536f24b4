"""What the judge saw in each episode of a rollout: which cubes each row moved, against the task's targets.

``object_accuracy`` says only right or wrong; this says how a row goes wrong (no cube moved, or the wrong one).
It reads the rollout stage's output and runs ``kw.evaluation.judge`` on each row's video as ``evaluate`` does, for
the episodes of ``--suite`` (default: the seen-task suite). Run after ``dvc repro``:

    python benchmarks/judge_verdicts.py [--suite libero_90_heldin] [--rows keyworld task_mean retrieval]

Prints one line per episode and, per row, the count of correct, no-motion and wrong-object verdicts.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from kw.data.prepared_split import PreparedDataset
from kw.evaluation.evaluate import judge_inputs
from kw.errors import InputError
from kw.evaluation.judge import judge
from kw.io import open_h5


def outcome(moved: list, targets: list) -> str:
    """``correct`` (exactly the targets moved), ``no motion`` (nothing moved) or ``wrong object``."""
    if sorted(moved) == sorted(targets):
        return "correct"
    return "no motion" if not moved else "wrong object"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollout", type=Path, default=Path("data/rollout/rollout.h5"))
    parser.add_argument("--prepared", type=Path, default=Path("data/prepared/eval.h5"))
    parser.add_argument("--raw", type=Path, default=Path("data/raw"))
    parser.add_argument("--suite", default="libero_90_heldin")
    parser.add_argument("--rows", nargs="+", default=["keyworld", "task_mean", "retrieval"])
    args = parser.parse_args()
    tally = {row: Counter() for row in args.rows}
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
                verdict = judge(ro[row][i], inputs["cubes"], inputs["start"], inputs["targets"], inputs["dest"])
                tally[row][outcome(verdict.moved, list(inputs["targets"]))] += 1
                cells.append(f"{row}: {','.join(verdict.moved) or '-'}")
            print(f"{int(e):4d}  {ep.instruction[:48]:48s}  target {','.join(inputs['targets'])}  |  "
                  + "  |  ".join(cells))
    print()
    for row, counts in tally.items():
        print(f"{row}: " + ", ".join(f"{k} {counts[k]}" for k in ("correct", "no motion", "wrong object")))


if __name__ == "__main__":
    try:
        main()
    except InputError as err:  # a missing file or row: its one line, not a traceback
        raise SystemExit(f"judge_verdicts: {err}") from None
