"""How strict is the judge's at-start rule with blurred videos? Every row of the run's rollout on the validation split.

``kw.evaluation.judge`` credits a motion only if the video first shows the cube at its place, holding
``visible_share`` of the saturated pixels it has there in the given frame (``VISIBLE_SHARE``), in one of the first
frames after frame 0. That rule is what rejects a video of another arrangement; it also rejects a cube drawn
softer than the render. This re-judges the rollout's stored videos (``data/rollout/rollout.h5``, what the evaluate
stage judged) of the validation episodes at the judge's share and lower ones: the ``vae`` row (the true motion
through the VAE) says how many true motions the rule rejects; ``static`` (the first frame repeated) and
``retrieval`` (another arrangement's training video) say what a looser rule would wrongly credit. ``carried``
counts the correct verdicts whose target is also seen in transit (``Verdict.carried``: in a frame between, its
colour away from both its place and where it ends; a cube that fades at its place while its colour appears on the
plate is not).
A calibration measurement for the judge, never a score: the evaluate stage's numbers stay the judge's own.

    python benchmarks/judge_visibility.py [--shares 0.5 0.35 0.25] [--output benchmarks/results/judge_visibility.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np
import yaml

from kw.data.prepared_split import PreparedDataset, is_validation
from kw.evaluation.evaluate import judge_inputs
from kw.evaluation.judge import VISIBLE_SHARE, judge
from kw.io import open_h5, write_json

ROWS = ("keyworld", "vae", "oracle", "retrieval", "static")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shares", type=float, nargs="+", default=[VISIBLE_SHARE, 0.35, 0.25])
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results/judge_visibility.json"))
    args = parser.parse_args()
    counts: dict = {f"{share:g}": {} for share in args.shares}  # share -> row -> {"moved", "placed"} episodes
    episodes = 0
    with open_h5("data/rollout/rollout.h5", "rollout", keys=("episode",)) as ro:
        with PreparedDataset("data/prepared/eval.h5") as ds:
            suites = ds.column("suite")
            for i, e in enumerate(ro["episode"][()]):
                if not is_validation(suites[int(e)]):
                    continue
                ep = ds[int(e)]
                inputs = judge_inputs(Path("data/raw"), ep.source, ep.demo, ep.steps, ep.frames.shape[1:3])
                if inputs is None:
                    raise SystemExit(f"judge_visibility: data/raw/{ep.source}, {ep.demo}: no object records")
                episodes += 1
                videos = {"truth": ep.frames, "static": np.repeat(ep.frames[:1], len(ep.frames), axis=0)}
                videos.update({row: ro[row][i] for row in ROWS if row in ro})
                for share in args.shares:
                    for row, video in videos.items():
                        verdict = judge(
                            video,
                            inputs["cubes"],
                            inputs["start"],
                            inputs["targets"],
                            inputs["dest"],
                            ep.frames[0],
                            visible_share=share,
                        )
                        tally = counts[f"{share:g}"].setdefault(row, {"moved": 0, "placed": 0, "carried": 0})
                        tally["moved"] += int(verdict.correct)
                        tally["placed"] += int(verdict.placed)
                        tally["carried"] += int(verdict.carried)
    params = yaml.safe_load(Path("params.yaml").read_text())
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    result = {
        "commit": commit,
        "profile": params.get("profile"),
        "split": "validation",
        "episodes": episodes,
        "judge_share": VISIBLE_SHARE,
        "by_share": counts,
    }
    print(json.dumps(result, indent=1))
    write_json(args.output, result)


if __name__ == "__main__":
    main()
