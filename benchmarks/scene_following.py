"""Scene-following of a trained run: one instruction, two first frames of different arrangements, and the share of
pairs in which the world model moved the cube standing at the target's place in each (``kw.evaluation
.scene_following``), beside the lookups that ignore the frame (retrieval, task_mean) and the VAE ceiling.

Reads the ``evaluate`` stage's per-episode table, so run it after ``dvc repro`` (seconds):

    python benchmarks/scene_following.py [--episodes reports/evaluate/episodes.csv] [--suite libero_90_heldin]

Writes ``benchmarks/results/scene_following.json``: per suite, the pair count and each row's share, with the
commit and the training seed the run used.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import pandas as pd
import yaml

from kw.evaluation.scene_following import scene_following

ROWS = ("keyworld", "vae", "retrieval", "task_mean")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=Path, default=Path("reports/evaluate/episodes.csv"))
    parser.add_argument("--suite", nargs="+", default=["libero_90_heldin", "libero_90_val"])
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results/scene_following.json"))
    args = parser.parse_args()
    table = pd.read_csv(args.episodes)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    params = yaml.safe_load(Path("params.yaml").read_text())
    result = {
        "commit": commit,
        "profile": params.get("profile"),
        "seed": params["train_generator"]["loop"]["seed"],
        "suites": {suite: scene_following(table, suite, ROWS) for suite in args.suite},
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    for suite, shares in result["suites"].items():
        print(f"{suite}: {shares['pairs']} pairs; " + ", ".join(f"{r} {shares[r]:.2f}" for r in ROWS if r in shares))
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
