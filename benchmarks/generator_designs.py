"""Which generator design moves the right object on seen tasks: object accuracy against head, noise levels and steps.

The seen-task question without new simulation: the first ``--heldin`` demos of every training task of the default
run's ``data/prepared/train.h5`` are held out (the same tasks from new initial states, as ``prepare.heldin_demos``
makes the ``libero_90_heldin`` suite), the generator is trained from scratch on the rest with the ``train_generator``
params plus ``--set`` overrides of ``train_generator.model``, and both the held-in demos and the 40 held-out
episodes are rolled out and scored as ``benchmarks/learning_curve.py`` scores them (``kw.rollout.rollout.imagine``
with the rollout params; the VAE, gap estimator and FILM are the default run's ``models/``). Work files go to
``--work``; each design's rows are merged into ``--out`` (CSV). Run after ``dvc repro``:

    python benchmarks/generator_designs.py token --set head_kind='"token"' head_channels=512
    python benchmarks/generator_designs.py token-t999 --steps 2000 4000 --set head_kind='"token"' \\
        head_channels=512 train_timesteps='[999,1000]'

``--steps`` evaluates at several budgets by resuming the same run (constant learning rate, exact resume).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import time
from pathlib import Path

import h5py
import pandas as pd
import torch

from learning_curve import score
from kw.config import load_section
from kw.data.prepared_split import PreparedDataset, PreparedWriter
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.train import train_generator
from kw.keyframes.selection import Selection, read_keyframes, write_selection
from kw.rollout.config import RolloutConfig
from kw.rollout.rollout import load_models


def split_heldin(prepared: Path, keyframes: Path, heldin: int, out: Path) -> None:
    """``out/{train,heldin}/{prepared,keyframes}/train.h5``: the first ``heldin`` demos of each task apart."""
    sel = read_keyframes(keyframes)
    with h5py.File(keyframes, "r") as f:
        attrs = dict(f.attrs)
    with PreparedDataset(prepared) as ds:
        tasks = ds.column("task")
        held = [i for i in range(len(ds)) if tasks[:i].count(tasks[i]) < heldin]
        parts = {"heldin": held, "train": [i for i in range(len(ds)) if i not in held]}
        first = ds[0]
        for name, chosen in parts.items():
            for sub in ("prepared", "keyframes"):
                (out / name / sub).mkdir(parents=True, exist_ok=True)
            with PreparedWriter(out / name / "prepared" / "train.h5", ds.num_frames, *first.frames.shape[1:3],
                                {n: v.shape[1] for n, v in first.states.items()}, ds.fps) as writer:
                for i in chosen:
                    writer.append(ds[i])
            write_selection(out / name / "keyframes" / "train.h5",
                            Selection(sel.indices[chosen], sel.eps[chosen], sel.exact[chosen], sel.method),
                            int(attrs["k"]), str(attrs["selection"]), float(attrs["keyframe_ratio"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="the design's name in the results")
    parser.add_argument("--set", nargs="*", default=[], help="train_generator.model overrides, key=JSON value")
    parser.add_argument("--steps", type=int, nargs="+", default=[2000])
    parser.add_argument("--heldin", type=int, default=1, help="demos per training task held in")
    parser.add_argument("--work", type=Path, default=Path("/tmp/kw-designs"))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/generator_designs.csv"))
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if not (args.work / "heldin" / "keyframes" / "train.h5").is_file():
        split_heldin(Path("data/prepared/train.h5"), Path("data/keyframes/train.h5"), args.heldin, args.work)
    cfg = load_section(TrainGeneratorConfig, "train_generator")
    overrides = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in args.set)}
    model_cfg = dataclasses.replace(cfg.model, **overrides)
    vae_cfg, rollout_cfg = load_section(VaeConfig, "train_vae.model"), load_section(RolloutConfig, "rollout")
    run = args.work / args.name
    with PreparedDataset(args.work / "heldin" / "prepared" / "train.h5") as ds:
        heldin = list(range(len(ds)))
    with PreparedDataset("data/prepared/eval.h5") as ds:
        held_out = list(range(len(ds)))
    rows = []
    for steps in sorted(args.steps):
        run_cfg = dataclasses.replace(cfg, model=model_cfg, loop=dataclasses.replace(cfg.loop, steps=steps))
        model = run / f"model-{steps}"
        started = time.perf_counter()
        if not (model / "transformer").is_dir():
            train_generator(args.work / "train" / "prepared", args.work / "train" / "keyframes", "models/vae", model,
                            run / "checkpoints", run / f"live-{steps}", run_cfg, vae_cfg)
        trained = time.perf_counter() - started
        models = load_models("models/vae", model, "models/gap", "models/interp", torch.device("cpu"))
        for split, prepared, keyframes, episodes in (
                ("heldin", args.work / "heldin" / "prepared" / "train.h5",
                 args.work / "heldin" / "keyframes" / "train.h5", heldin),
                ("heldout", Path("data/prepared/eval.h5"), Path("data/keyframes/eval.h5"), held_out)):
            row = {"design": args.name, "overrides": " ".join(args.set), "steps": steps, "split": split,
                   "episodes": len(episodes), "train_seconds": round(trained)}
            row.update(score(models, prepared, keyframes, episodes, rollout_cfg, Path("data/raw")))
            rows.append(row)
            print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    table = pd.DataFrame(rows)
    if args.out.is_file():
        old = pd.read_csv(args.out)
        key = ["design", "steps", "split"]
        table = pd.concat([old[~old.set_index(key).index.isin(table.set_index(key).index)], table])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False, float_format="%.6g")


if __name__ == "__main__":
    main()
