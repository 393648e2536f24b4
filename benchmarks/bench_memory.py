"""Peak memory of the data stages as the input grows: does it stay flat?

For each dataset size (default 500 and 5,000 episodes, procedural backend at 32x32 so the raw files stay a few GB)
the embedded source writes LIBERO files, then each step runs in a child process of its own and its peak resident
memory is read from the kernel (``os.wait4`` rusage, ``ru_maxrss``):

- ``simulate`` / ``prepare`` / ``keyframes``: the real stage scripts (``stages/<name>.py``) with a params file;
- ``generator latents``: the full profile's training-data path (``train_generator.latent_cache=disk``): every
  training clip streamed from the prepared split through a small CogVideoX VAE into the latent file.

    python benchmarks/bench_memory.py                     # 500 and 5000 episodes (~15 min on 2 cores)
    python benchmarks/bench_memory.py --sizes 200 2000 --workdir /tmp/kw-mem

Prints a table: peak RSS in MiB per step and size, and the ratio of the largest to the smallest size.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

from kw.tools.params import compose_params

REPO = Path(__file__).resolve().parents[1]


def layout(episodes: int) -> dict:
    """A simulate section giving ``episodes`` demos: 80% in libero_90, 20% over the four held-out suites."""
    per_task = 20
    train_tasks = max(1, round(0.8 * episodes / per_task))
    eval_tasks = max(1, round(0.2 * episodes / (4 * 5)))
    return {"backend": "procedural", "seed": 0, "train_tasks": train_tasks, "eval_tasks": eval_tasks,
            "demos_per_task": per_task, "eval_demos_per_task": 5, "image_size": 32, "workers": 1}


def run_measured(args: list, cwd: Path) -> tuple[float, float]:
    """Run ``args``; return (peak RSS MiB of the child and its waited-for descendants, wall seconds)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    start = time.perf_counter()
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stderr = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{args} failed ({proc.returncode}):\n{stderr.decode()[-3000:]}")
    return usage.ru_maxrss / 1024, time.perf_counter() - start  # Linux: ru_maxrss in KiB


def latents_child(work: Path) -> None:
    """The disk latent cache over the prepared training split (a child process of the benchmark)."""
    import torch

    from kw.generator.config import GeneratorConfig, VaeConfig
    from kw.generator.latent_cache import disk_cache
    from kw.generator.model import encode_clip_batches
    from kw.generator.vae import build_vae
    from kw.training.samples import KeyframeClips

    torch.manual_seed(0)
    vae = build_vae(VaeConfig(block_out_channels=[4, 8, 8], norm_num_groups=4)).eval()
    clips = KeyframeClips(work / "prepared" / "train.h5", work / "keyframes" / "train.h5")
    batches = encode_clip_batches(vae, clips, GeneratorConfig(), seed=0, batch=8)
    store = disk_cache(work / "latents", "bench", batches, len(clips))
    print(json.dumps({"clips": store.rows()}))


def measure(episodes: int, root: Path) -> dict:
    work = root / f"n{episodes}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    params = yaml.safe_load(compose_params(["profile=smoke"], REPO / "conf"))
    params["simulate"] = layout(episodes)
    (work / "params.yaml").write_text(yaml.safe_dump(params))
    stage = lambda name, *argv: [sys.executable, str(REPO / "stages" / f"{name}.py"), *argv]  # noqa: E731
    steps = {
        "simulate": stage("simulate", "raw", "sheets", "m_sim.json"),
        "prepare": stage("prepare", "raw", "prepared", "m_prep.json"),
        "keyframes": stage("keyframes", "prepared", "keyframes", "kreports", "m_kf.json"),
        "generator latents": [sys.executable, __file__, "--latents-child", str(work)],
    }
    row = {}
    for name, args in steps.items():
        rss, seconds = run_measured(args, work)
        row[name] = (rss, seconds)
        print(f"  {episodes} episodes, {name}: peak RSS {rss:.0f} MiB, {seconds:.1f} s", flush=True)
    counts = json.loads((work / "m_prep.json").read_text())
    row["episodes_out"] = counts["episodes_out"]
    row["raw_mb"] = sum(p.stat().st_size for p in (work / "raw").rglob("*") if p.is_file()) / 2**20
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 5000])
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/kw-bench-memory"))
    parser.add_argument("--keep", action="store_true", help="keep the generated data")
    parser.add_argument("--latents-child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.latents_child:
        return latents_child(args.latents_child)
    rows = {}
    for n in args.sizes:
        rows[n] = measure(n, args.workdir)
        if not args.keep:
            shutil.rmtree(args.workdir / f"n{n}" / "raw")
    steps = [k for k in rows[args.sizes[0]] if isinstance(rows[args.sizes[0]][k], tuple)]
    lo, hi = args.sizes[0], args.sizes[-1]
    print(f"\n| step | " + " | ".join(f"{n} episodes: peak RSS MiB (s)" for n in args.sizes)
          + f" | RSS ratio {hi}/{lo} |")
    print("|---" * (len(args.sizes) + 2) + "|")
    for step in steps:
        cells = " | ".join(f"{rows[n][step][0]:.0f} ({rows[n][step][1]:.0f} s)" for n in args.sizes)
        print(f"| {step} | {cells} | {rows[hi][step][0] / rows[lo][step][0]:.2f} |")
    print("\nprepared episodes: " + ", ".join(f"{rows[n]['episodes_out']} of {n}" for n in args.sizes)
          + "; raw data: " + ", ".join(f"{rows[n]['raw_mb']:.0f} MB" for n in args.sizes))


if __name__ == "__main__":
    main()
