"""The headline numbers over training seeds: the committed run beside the DVC experiments that differ from it only
in ``train_generator.loop.seed`` (the generator's initialisation, noise draws and batch order; data, VAE, gaps and
FILM stay the committed run's).

Queue the seeds first, then read them back (``dvc exp show --json``; nothing is retrained here):

    dvc exp run --queue -n seed1 -S train_generator.loop.seed=1
    dvc exp run --queue -n seed2 -S train_generator.loop.seed=2
    dvc queue start --jobs 1                      # one at a time: two trainings on 2 cores run 4-5x slower each
    python benchmarks/seed_spread.py [--rev COMMIT]      # the commit the seeds were run on (default HEAD)

Writes ``benchmarks/results/seed_spread.json``: per seed, the experiment's name and commit, each suite's object and
placement accuracy (shares; episodes per suite beside them) and KeyWorld's PSNR minus static's; then each
metric's minimum, maximum and mean over the seeds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

SEED_KEY = ("train_generator", "loop", "seed")
SUITES = ("libero_90_heldin", "libero_spatial", "libero_90_val")
METRICS = ("object_accuracy", "placement_accuracy")


def flatten(tree: dict, prefix: tuple = ()) -> dict:
    """Nested params -> ``{("a", "b"): value}``."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, prefix + (key,)))
        else:
            out[prefix + (key,)] = value
    return out


def runs(show: list) -> list:
    """``(name, rev, params, metrics)`` of the baseline (first) and each of its finished experiments, from ``dvc exp
    show --json``; exits with one line when the baseline has no params or metrics to compare with."""
    out = []
    for row in show:
        if row.get("rev") == "workspace":
            continue
        data = row.get("data") or {}
        if not ((data.get("params") or {}).get("params.yaml") and (data.get("metrics") or {}).get("metrics/eval.json")):
            sys.exit(f"seed_spread: the baseline {row.get('rev', '?')[:10]} has no params.yaml or metrics/eval.json")
        # a queued or running experiment shows its baseline's metrics: only finished ones count
        finished = [
            e for e in row.get("experiments") or [] if (e.get("executor") or {}).get("state") in (None, "success")
        ]
        candidates = [row] + [rev for exp in finished for rev in exp.get("revs", [])]
        for rev in candidates:
            data = rev.get("data") or {}
            params = ((data.get("params") or {}).get("params.yaml") or {}).get("data")
            metrics = ((data.get("metrics") or {}).get("metrics/eval.json") or {}).get("data")
            if params and metrics:
                out.append((rev.get("name") or rev["rev"][:7], rev["rev"], flatten(params), metrics))
    return out


def seed_runs(all_runs: list) -> list:
    """The baseline (first) and the runs whose params differ from it in the seed alone, one per seed."""
    base = all_runs[0][2]
    chosen, seeds = [], set()
    for run in all_runs:
        params = run[2]
        differs = {k for k in set(base) | set(params) if base.get(k) != params.get(k)}
        if differs <= {SEED_KEY} and params.get(SEED_KEY) not in seeds:
            chosen.append(run)
            seeds.add(params.get(SEED_KEY))
    return chosen


def summarise(chosen: list, episodes: dict) -> dict:
    """Per seed and over the seeds (min, max, mean) of each suite's accuracies and PSNR gain over static."""
    per_seed = []
    for name, rev, params, metrics in sorted(chosen, key=lambda run: run[2][SEED_KEY]):
        row = {"seed": params[SEED_KEY], "name": name, "rev": rev, "suites": {}}
        for suite in SUITES:
            values = {m: metrics[f"keyworld/{suite}/{m}"] for m in METRICS}
            values["psnr_minus_static"] = metrics[f"keyworld/{suite}/psnr"] - metrics[f"static/{suite}/psnr"]
            values["episodes"] = episodes.get(suite)
            row["suites"][suite] = values
        per_seed.append(row)
    spread = {}
    for suite in SUITES:
        spread[suite] = {}
        for m in (*METRICS, "psnr_minus_static"):
            vals = [r["suites"][suite][m] for r in per_seed]
            spread[suite][m] = {"min": min(vals), "max": max(vals), "mean": sum(vals) / len(vals)}
    return {"seeds": [r["seed"] for r in per_seed], "runs": per_seed, "spread": spread}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results/seed_spread.json"))
    parser.add_argument("--episodes", type=Path, default=Path("reports/evaluate/episodes.csv"))
    parser.add_argument("--rev", default="HEAD", help="the commit the seed experiments were run on (their baseline)")
    args = parser.parse_args()
    shown = subprocess.run(
        [sys.executable, "-m", "dvc", "exp", "show", "--json", "--rev", args.rev], capture_output=True, text=True
    )
    if shown.returncode:
        sys.exit(f"seed_spread: dvc exp show failed: {shown.stderr.strip().splitlines()[-1:]}")
    chosen = seed_runs(runs(json.loads(shown.stdout)))
    if len(chosen) < 2:
        sys.exit(
            f"seed_spread: no finished experiment on {args.rev} differs from it in train_generator.loop.seed alone "
            "(`dvc exp list --all-commits` shows which commits have experiments; pass one as --rev)"
        )
    episodes = {}
    if args.episodes.exists():
        import pandas as pd

        table = pd.read_csv(args.episodes)
        episodes = {s: int((table["suite"] == s).sum()) for s in SUITES}
    result = summarise(chosen, episodes)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=2) + "\n")
    for suite, values in result["spread"].items():
        line = ", ".join(f"{m} {v['min']:.2f} to {v['max']:.2f} (mean {v['mean']:.2f})" for m, v in values.items())
        print(f"{suite} over seeds {result['seeds']}: {line}")
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
