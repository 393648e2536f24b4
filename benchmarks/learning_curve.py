"""Where the tiny world model saturates (issue 13): object accuracy and quality against training budget and data.

The generator is trained again from scratch (same params as ``train_generator``) on the first ``D`` demos of every
training task, for each ``D`` in ``--demos``, and evaluated at each budget in ``--steps`` by resuming its own
checkpoints (the loop's constant learning rate and exact resume make stopping at 2000 and continuing to 4000 the
same run as 4000 straight). The VAE, gap estimator and FILM are the default run's (``models/``). Each model is
rolled out like the rollout stage (``kw.rollout.rollout.imagine``, the rollout params) on

- ``eval``: the held-out episodes (unseen instructions and layouts: what ``metrics/eval.json`` reports), and
- ``train``: up to ``--train-episodes`` episodes the generator was trained on (held in),

and scored as ``evaluate`` scores (PSNR / SSIM over frames 1..80, key-frame PSNR / SSIM, the judge's object
accuracy), beside the static row. A model that fits held-in episodes but not held-out ones is limited by
generalisation, not by its budget. Work files go to ``--work`` (checkpoints, models, subset files: nothing in the
repository is touched); results to ``--out`` (CSV) and stdout (a markdown table). Run after ``dvc repro``:

    python benchmarks/learning_curve.py [--demos 2 4 6] [--steps 500 1000 2000 4000] [--work /tmp/kw-curve]
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import torch

from kw.config import load_section
from kw.data.prepared_split import PreparedDataset, PreparedWriter
from kw.evaluation.evaluate import judge_inputs, keyframe_quality, predicted_quality
from kw.evaluation.judge import judge
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.train import train_generator
from kw.keyframes.selection import Selection, read_keyframes, write_selection
from kw.rollout.config import RolloutConfig
from kw.rollout.rollout import imagine, load_models
from kw.training.samples import to_model, to_uint8


def write_subset(prepared: Path, keyframes: Path, demos: int, out: Path) -> None:
    """The first ``demos`` episodes of every task of ``prepared``/``keyframes`` (``train.h5``) as a prepared and a
    key-frame folder under ``out`` (``out/prepared/train.h5``, ``out/keyframes/train.h5``)."""
    with PreparedDataset(prepared) as ds:
        tasks = ds.column("task")
        chosen = [i for i in range(len(ds)) if tasks[:i].count(tasks[i]) < demos]
        (out / "prepared").mkdir(parents=True, exist_ok=True)
        first = ds[0]
        with PreparedWriter(out / "prepared" / "train.h5", ds.num_frames, *first.frames.shape[1:3],
                            {n: v.shape[1] for n, v in first.states.items()}, ds.fps) as writer:
            for i in chosen:
                writer.append(ds[i])
    sel = read_keyframes(keyframes)
    with h5py.File(keyframes, "r") as f:
        attrs = dict(f.attrs)
    (out / "keyframes").mkdir(parents=True, exist_ok=True)
    subset = Selection(sel.indices[chosen], sel.eps[chosen], sel.exact[chosen], sel.method)
    write_selection(out / "keyframes" / "train.h5", subset, int(attrs["k"]), str(attrs["selection"]),
                    float(attrs["keyframe_ratio"]))


def score(models, prepared: Path, keyframes: Path, episodes: list, cfg: RolloutConfig, raw: Path) -> dict:
    """Roll out ``episodes`` of one split and score them as ``evaluate`` does: means over the episodes."""
    sel = read_keyframes(keyframes)
    rows = []
    with PreparedDataset(prepared) as ds:
        instructions = ds.column("instruction")
        for start in range(0, len(episodes), cfg.batch_size):
            batch = episodes[start:start + cfg.batch_size]
            clips = np.stack([ds.frames(e) for e in batch])
            seeds = [int(np.random.default_rng([cfg.seed, e]).integers(2**62)) for e in batch]
            answer = imagine(models, to_model(clips[:, 0]), [instructions[e] for e in batch], seeds,
                             sel.indices.shape[1], clips.shape[1], cfg, sel.known_gaps())
            videos, keys = to_uint8(answer.video), to_uint8(answer.keyframes)
            for i, e in enumerate(batch):
                ep, truth = ds[e], clips[i]
                row = {f"keyworld/{k}": v for k, v in predicted_quality(videos[i], truth).items()}
                row.update({f"static/{k}": v for k, v in
                            predicted_quality(np.repeat(truth[:1], len(truth), 0), truth).items()})
                row.update(keyframe_quality(keys[i], truth, sel.indices[e]))
                inputs = judge_inputs(raw, ep.source, ep.demo, ep.steps, truth.shape[1:3])
                if inputs is not None:
                    verdict = judge(videos[i], inputs["cubes"], inputs["start"], inputs["targets"], inputs["dest"],
                                    truth[0])
                    row["keyworld/object_accuracy"] = float(verdict.correct)
                rows.append(row)
    return pd.DataFrame(rows).mean().to_dict()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demos", type=int, nargs="+", default=[2, 4, 6], help="training demos per task")
    parser.add_argument("--steps", type=int, nargs="+", default=[500, 1000, 2000, 4000], help="generator budgets")
    parser.add_argument("--train-episodes", type=int, default=40, help="held-in episodes scored per model")
    parser.add_argument("--work", type=Path, default=Path("/tmp/kw-curve"))
    parser.add_argument("--out", type=Path, default=Path("reports/learning_curve.csv"))
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    cfg = load_section(TrainGeneratorConfig, "train_generator")
    vae_cfg = load_section(VaeConfig, "train_vae.model")
    rollout_cfg = load_section(RolloutConfig, "rollout")
    data, raw = Path("data"), Path("data/raw")
    with PreparedDataset(data / "prepared" / "eval.h5") as ds:
        eval_episodes = list(range(len(ds)))
    results = []
    for demos in sorted(args.demos):
        work = args.work / f"demos-{demos}"
        if not (work / "keyframes" / "train.h5").is_file():
            write_subset(data / "prepared" / "train.h5", data / "keyframes" / "train.h5", demos, work)
        with PreparedDataset(work / "prepared" / "train.h5") as ds:
            count = len(ds)
        held_in = [int(i) for i in np.linspace(0, count - 1, min(args.train_episodes, count)).round()]
        for steps in sorted(args.steps):
            run_cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, steps=steps))
            model = work / f"generator-{steps}"
            started = time.perf_counter()
            if not (model / "transformer").is_dir():
                train_generator(work / "prepared", work / "keyframes", "models/vae", model, work / "checkpoints",
                                work / f"loss-{steps}.csv", run_cfg, vae_cfg)
            trained = time.perf_counter() - started  # since the previous budget (0: trained before)
            models = load_models("models/vae", model, "models/gap", "models/interp", torch.device("cpu"))
            for split, prepared, keyframes, episodes in (
                    ("train", work / "prepared" / "train.h5", work / "keyframes" / "train.h5", held_in),
                    ("eval", data / "prepared" / "eval.h5", data / "keyframes" / "eval.h5", eval_episodes)):
                row = {"demos_per_task": demos, "train_episodes": count, "steps": steps, "split": split,
                       "episodes": len(episodes), "train_seconds": round(trained, 1)}
                row.update(score(models, prepared, keyframes, episodes, rollout_cfg, raw))
                results.append(row)
                print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
            save(results, args.out)
    print(pd.DataFrame(results).to_markdown(index=False, floatfmt=".3f"))


def save(results: list, out: Path) -> None:
    """Merge ``results`` into the CSV at ``out`` (rows of the same demos, steps and split are replaced), so that
    runs over different ``--demos`` / ``--steps`` add up to one curve."""
    key = ["demos_per_task", "steps", "split"]
    table = pd.DataFrame(results)
    if out.is_file():
        old = pd.read_csv(out)
        table = pd.concat([old[~old.set_index(key).index.isin(table.set_index(key).index)], table])
    out.parent.mkdir(parents=True, exist_ok=True)
    table.sort_values(key).to_csv(out, index=False)


if __name__ == "__main__":
    main()
