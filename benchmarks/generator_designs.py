"""Which generator design moves the right object on seen tasks: object accuracy against design and training steps.

Each design is the ``train_generator`` params plus ``--set`` overrides of ``train_generator.model`` (and ``--loop``
overrides of ``train_generator.loop``), trained from scratch on the default run's ``data/prepared/train.h5`` exactly
as the stage trains, then rolled out and scored on the run's own ``data/prepared/eval.h5`` suites as
``benchmarks/learning_curve.py`` scores them (``kw.rollout.rollout.imagine`` with the rollout params; the VAE, gap
estimator and FILM are the default run's ``models/``): ``heldin`` is the seen-task suite ``libero_90_heldin`` (every
training task from a new initial state), ``heldout`` the paper's four suites, ``train`` the first training episode
of each task, scored in sample (a design that moves the cube there and not on ``heldin`` memorises episodes). Work
files go to ``--work``; each design's rows are merged into ``--out`` (CSV). Run after ``dvc repro``:

    python benchmarks/generator_designs.py plain
    python benchmarks/generator_designs.py token --steps 2000 4000 --set head_kind='"token"' head_channels=512

``--steps`` evaluates at several budgets by resuming the same run (constant learning rate, exact resume; with
``--loop lr_decay_steps=N`` each budget is a run of its own, as the decay reads the run's length);
``--splits heldin`` skips the held-out suites; ``--model-of D --rollout ...`` scores design D's models with
other sampler settings.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from learning_curve import score
from kw.config import load_section
from kw.data.prepared_split import PreparedDataset
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.train import train_generator
from kw.rollout.config import RolloutConfig
from kw.rollout.rollout import load_models

HELDIN = "libero_90_heldin"


def parse_overrides(pairs: list) -> dict:
    """``["key=JSON", ...]`` -> ``{key: value}``."""
    return {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in pairs)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="the design's name in the results")
    parser.add_argument("--set", nargs="*", default=[], help="train_generator.model overrides, key=JSON value")
    parser.add_argument("--loop", nargs="*", default=[], help="train_generator.loop overrides, key=JSON value")
    parser.add_argument("--rollout", nargs="*", default=[], help="rollout overrides (the sampler), key=JSON value")
    parser.add_argument("--model-of", default="", help="score the models another design trained (sampler trials)")
    parser.add_argument("--steps", type=int, nargs="+", default=[2000])
    parser.add_argument("--splits", nargs="+", default=["heldin", "heldout"], choices=["heldin", "heldout", "train"])
    parser.add_argument("--work", type=Path, default=Path("/tmp/kw-designs"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/generator_designs.csv"))
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    cfg = load_section(TrainGeneratorConfig, "train_generator")
    model_cfg = dataclasses.replace(cfg.model, **parse_overrides(args.set))
    loop_cfg = dataclasses.replace(cfg.loop, **parse_overrides(args.loop))
    vae_cfg = load_section(VaeConfig, "train_vae.model")
    rollout_cfg = dataclasses.replace(load_section(RolloutConfig, "rollout"), **parse_overrides(args.rollout))
    run = args.work / (args.model_of or args.name)
    files = {split: (Path(f"data/prepared/{name}.h5"), Path(f"data/keyframes/{name}.h5"))
             for split, name in (("heldin", "eval"), ("heldout", "eval"), ("train", "train"))}
    with PreparedDataset(files["heldin"][0]) as ds:
        suites = ds.column("suite")
    with PreparedDataset(files["train"][0]) as ds:
        tasks = ds.column("task")
    episodes = {"heldin": [i for i, s in enumerate(suites) if s == HELDIN],
                "heldout": [i for i, s in enumerate(suites) if s != HELDIN],
                "train": sorted(np.unique(tasks, return_index=True)[1].tolist())}  # each task's first episode
    rows = []
    for steps in sorted(args.steps):
        run_cfg = dataclasses.replace(cfg, model=model_cfg, loop=dataclasses.replace(loop_cfg, steps=steps))
        model = run / f"model-{steps}"
        started = time.perf_counter()
        if not (model / "transformer").is_dir():
            train_generator("data/prepared", "data/keyframes", "models/vae", model, run / "checkpoints",
                            run / f"live-{steps}", run_cfg, vae_cfg)
        trained = time.perf_counter() - started
        models = load_models("models/vae", model, "models/gap", "models/interp", torch.device("cpu"), rollout_cfg)
        for split in args.splits:
            row = {"design": args.name, "overrides": " ".join(args.set + args.loop + args.rollout), "steps": steps, "split": split,
                   "episodes": len(episodes[split]), "train_seconds": round(trained)}
            row.update(score(models, *files[split], episodes[split], rollout_cfg, Path("data/raw")))
            rows.append(row)
            print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    table = pd.DataFrame(rows)
    if args.out.is_file():
        old = pd.read_csv(args.out)
        key = ["design", "steps", "split"]
        # a model trained by an earlier call and only scored again keeps the training time measured then
        earlier = old.set_index(key)["train_seconds"]
        rescored = (table["train_seconds"] == 0) & table.set_index(key).index.isin(earlier.index) & \
            (not args.model_of)
        table.loc[rescored, "train_seconds"] = earlier.reindex(table[rescored].set_index(key).index).to_numpy()
        table = pd.concat([old[~old.set_index(key).index.isin(table.set_index(key).index)], table])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False, float_format="%.6g")


if __name__ == "__main__":
    main()
