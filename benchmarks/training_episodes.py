"""Does the generator move the right cube on its own training episodes? Fitting against generalising.

For ``--per-task`` training episodes of each training goal (``data/prepared/train.h5``, file order), the run's
models generate the key frames from the episode's first frame and instruction, as the rollout does (one seed per
episode, frame 0 the given frame), and ``kw.evaluation.judge`` judges those key frames, anchored to the given first
frame, beside the true key frames (the judge's own check). A generator that fails here as often as on the validation
split does not fit its training clips: more data cannot be the first lever, capacity and training length are.
``--split validation`` judges the validation split's episodes instead (``libero_90_val`` of ``eval.h5``, as
the rollout's own scores do). ``--given-path`` (a generator with ``train_generator.model.path``) gives it the true
path, where the end effector is at each true key frame, instead of its own plan's: the ceiling of that design, what
the frames would be if the plan were right (a diagnosis, never a score). ``--visible-share`` judges with another
at-start share than the judge's (``benchmarks/judge_visibility.py`` says why).
Reads the workspace's models, so run it after ``dvc repro`` (or after ``dvc exp apply NAME``); a minute on 2 cores:

    python benchmarks/training_episodes.py [--per-task 3] [--split train|validation] [--given-path] [--visible-share S]
        [--output benchmarks/results/training_episodes.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
from pathlib import Path

import numpy as np
import torch
import yaml

from kw.config import structured
from kw.data.prepared_split import PreparedDataset, is_validation
from kw.errors import InputError
from kw.evaluation.evaluate import judge_inputs
from kw.evaluation.judge import VISIBLE_SHARE, judge
from kw.generator.train import path_targets
from kw.io import write_json
from kw.keyframes.selection import read_keyframes
from kw.rollout.config import RolloutConfig
from kw.rollout.pipeline import KeyWorld, with_given_first
from kw.visual.tensors import to_model, to_uint8


def first_per_task(instructions: list, per_task: int) -> list:
    """The first ``per_task`` episode indices of each instruction, in file order."""
    counts: dict = {}
    chosen = []
    for e, text in enumerate(instructions):
        if counts.get(text, 0) < per_task:
            chosen.append(e)
            counts[text] = counts.get(text, 0) + 1
    return chosen


def generator_md5(lock: Path) -> str | None:
    """The md5 ``dvc.lock`` records for ``models/generator``: which run's (or experiment's) generator was judged,
    since the commit alone does not say so after ``dvc exp apply`` or a checkout of another lock."""
    if not lock.exists():
        return None
    stage = (yaml.safe_load(lock.read_text()).get("stages") or {}).get("train_generator") or {}
    return next((out.get("md5") for out in stage.get("outs", []) if out.get("path") == "models/generator"), None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-task", type=int, default=3)
    parser.add_argument("--split", choices=("train", "validation"), default="train")
    parser.add_argument("--given-path", action="store_true", help="the true path instead of the plan's (a ceiling)")
    parser.add_argument(
        "--visible-share", type=float, default=VISIBLE_SHARE, help="the judge's at-start share (a calibration check)"
    )
    parser.add_argument("--output", type=Path, default=Path("benchmarks/results/training_episodes.json"))
    args = parser.parse_args()
    params = yaml.safe_load(Path("params.yaml").read_text())
    cfg = structured(RolloutConfig, params["rollout"], "rollout", "params.yaml")  # as the rollout stage samples
    models = KeyWorld.load("models/vae", "models/generator", "models/gap", "models/interp", torch.device("cpu"), cfg)
    split = "train" if args.split == "train" else "eval"
    keys = read_keyframes(f"data/keyframes/{split}.h5").indices  # (N, K) true key-frame indices
    transformer = models.pipeline.transformer
    has_path = bool(getattr(transformer.config, "path", False))
    if args.given_path and not has_path:
        raise InputError("--given-path: the workspace's generator has no path (train_generator.model.path)")
    if has_path:  # the true path, to give it (--given-path) or to measure how far the plan's misses it
        patch_t = params["train_generator"]["model"]["patch_size_t"]
        paths = path_targets(Path(f"data/prepared/{split}.h5"), Path("data/raw"), keys, patch_t)  # (N, T', 2)
    misses = []  # the plan's path against the true one, prepared-image pixels per latent frame
    moved = placed = truth_moved = 0
    lines = []
    with PreparedDataset(f"data/prepared/{split}.h5") as ds:
        suites = ds.column("suite")
        order = [e for e in range(len(ds)) if split == "train" or is_validation(suites[e])]
        instructions = ds.column("instruction")
        chosen = [order[i] for i in first_per_task([instructions[e] for e in order], args.per_task)]
        for e in chosen:
            ep = ds[e]
            first = to_model(ep.frames[:1])  # (1, 3, H, W)
            seed = int(np.random.default_rng([cfg.seed, e]).integers(2**62))
            given = transformer.path_given(paths[e : e + 1]) if args.given_path else contextlib.nullcontext()
            with given:
                generated = models.generate_keyframes(first, [ep.instruction], keys.shape[1], cfg, [seed]).cpu()
            if has_path:  # the last call's plan (one sampling step, no guidance batch: this episode's)
                planned = transformer.last_plan[0, :, -2:].float().cpu()
                scale = torch.tensor(ep.frames.shape[2:0:-1], dtype=torch.float32) / 2  # (W, H) / 2 pixels per unit
                misses.append(((planned - paths[e]) * scale).norm(dim=-1).mean().item())
            generated = to_uint8(with_given_first(generated, first))[0]  # (K, H, W, 3)
            inputs = judge_inputs(Path("data/raw"), ep.source, ep.demo, ep.steps, ep.frames.shape[1:3])
            if inputs is None:
                raise InputError(
                    f"data/raw/{ep.source}, {ep.demo}: no object_positions, cameras or obj_of_interest; the judge "
                    "needs the simulator's records (data.source=simulate)"
                )
            args_judge = (inputs["cubes"], inputs["start"], inputs["targets"], inputs["dest"], ep.frames[0])
            share = {"visible_share": args.visible_share}
            verdict, truth = judge(generated, *args_judge, **share), judge(ep.frames[keys[e]], *args_judge, **share)
            moved, placed, truth_moved = moved + verdict.correct, placed + verdict.placed, truth_moved + truth.correct
            lines.append(f"{e:4d} {ep.instruction}: moved {verdict.correct}, placed {verdict.placed}")
    print("\n".join(lines))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    result = {
        "commit": commit,
        "generator_md5": generator_md5(Path("dvc.lock")),
        "profile": params.get("profile"),
        "generator_steps": params["train_generator"]["loop"]["steps"],
        "split": args.split,
        "given_path": args.given_path,
        "visible_share": args.visible_share,
        "episodes": len(chosen),
        "keyworld_moved": int(moved),
        "keyworld_placed": int(placed),
        "truth_moved": int(truth_moved),
    }
    if misses:
        result["plan_path_miss_px"] = round(float(np.mean(misses)), 2)
    print(json.dumps(result))
    write_json(args.output, result)


if __name__ == "__main__":
    try:
        main()
    except InputError as err:  # raw files without the simulator's records: one line, not a traceback
        raise SystemExit(f"training_episodes: {err}") from None
