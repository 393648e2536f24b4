"""Peak memory of the data stages as the input grows: does it stay flat?

For each dataset size (default 500 and 5,000 episodes, procedural backend at 32x32 so the raw files stay a few GB)
the embedded source writes LIBERO files, then each step runs in a child process of its own and its peak resident
memory is read from the kernel (``os.wait4`` rusage, ``ru_maxrss``):

- ``simulate`` / ``prepare`` / ``keyframes``: the real stage scripts (``stages/<name>.py``) with a params file;
- ``generator latents``: the full profile's training-data path (``train_generator.latent_cache=disk``): every
  training clip streamed from the prepared split through a small CogVideoX VAE into the latent file;
- ``rollout`` (with ``--rollout``): the real rollout stage over every held-out episode (a fifth of the dataset),
  with the smoke profile's models trained for 2 steps each by the real training stages (untimed, unmeasured).

Stages run with the exact commands of ``dvc.yaml``, in a work folder laid out like the repository.

    python benchmarks/bench_memory.py                     # 500 and 5000 episodes (~15 min on 2 cores)
    python benchmarks/bench_memory.py --sizes 200 2000 --rollout      # rollout of 40 vs 400 held-out episodes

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
    return {
        "backend": "procedural",
        "seed": 0,
        "train_tasks": train_tasks,
        "eval_tasks": eval_tasks,
        "demos_per_task": per_task,
        "eval_demos_per_task": 5,
        "image_size": 32,
        "workers": 1,
    }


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
    clips = KeyframeClips(work / "data" / "prepared" / "train.h5", work / "data" / "keyframes" / "train.h5")
    batches = encode_clip_batches(vae, clips, GeneratorConfig(), seed=0, batch=8)
    store = disk_cache(work / "latents", "bench", batches, len(clips))
    print(json.dumps({"clips": store.rows()}))


def dvc_command(stage: str) -> list:
    """``dvc.yaml``'s command of ``stage``, with this interpreter and the repository's stage script."""
    argv = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"][stage]["cmd"].split()
    assert argv[0] == "python" and argv[1] == f"stages/{stage}.py", argv
    return [sys.executable, str(REPO / argv[1]), *argv[2:]]


def measure(episodes: int, root: Path, with_rollout: bool) -> dict:
    work = root / f"n{episodes}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    params = yaml.safe_load(compose_params(["profile=smoke"], REPO / "conf"))
    params["simulate"] = layout(episodes)
    for stage in ("train_vae", "train_generator", "train_gap", "train_interp"):
        params[stage]["loop"].update(steps=2, checkpoint_every=2)
    params["rollout"]["max_episodes"] = 0  # every held-out episode
    (work / "params.yaml").write_text(yaml.safe_dump(params))
    steps = {name: dvc_command(name) for name in ("simulate", "prepare", "keyframes")}
    steps["generator latents"] = [sys.executable, __file__, "--latents-child", str(work)]
    row = {}
    for name, args in steps.items():
        rss, seconds = run_measured(args, work)
        row[name] = (rss, seconds)
        print(f"  {episodes} episodes, {name}: peak RSS {rss:.0f} MiB, {seconds:.1f} s", flush=True)
    if with_rollout:
        for stage in ("train_vae", "train_generator", "train_gap", "train_interp"):
            run_measured(dvc_command(stage), work)
        rss, seconds = run_measured(dvc_command("rollout"), work)
        row["rollout"] = (rss, seconds)
        rolled = json.loads((work / "data" / "rollout" / "meta.json").read_text())["episodes"]
        print(f"  {episodes} episodes, rollout of {rolled}: peak RSS {rss:.0f} MiB, {seconds:.1f} s", flush=True)
    counts = json.loads((work / "metrics" / "prepare.json").read_text())
    row["episodes_out"] = counts["episodes_out"]
    row["raw_mb"] = sum(p.stat().st_size for p in (work / "data" / "raw").rglob("*") if p.is_file()) / 2**20
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[500, 5000])
    parser.add_argument("--workdir", type=Path, default=Path("/tmp/kw-bench-memory"))
    parser.add_argument("--keep", action="store_true", help="keep the generated data")
    parser.add_argument("--rollout", action="store_true", help="also measure the rollout stage")
    parser.add_argument("--latents-child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.latents_child:
        return latents_child(args.latents_child)
    rows = {}
    for n in args.sizes:
        rows[n] = measure(n, args.workdir, args.rollout)
        if not args.keep:
            shutil.rmtree(args.workdir / f"n{n}" / "data" / "raw")
    steps = [k for k in rows[args.sizes[0]] if isinstance(rows[args.sizes[0]][k], tuple)]
    lo, hi = args.sizes[0], args.sizes[-1]
    print(
        "\n| step | " + " | ".join(f"{n} episodes: peak RSS MiB (s)" for n in args.sizes) + f" | RSS ratio {hi}/{lo} |"
    )
    print("|---" * (len(args.sizes) + 2) + "|")
    for step in steps:
        cells = " | ".join(f"{rows[n][step][0]:.0f} ({rows[n][step][1]:.0f} s)" for n in args.sizes)
        print(f"| {step} | {cells} | {rows[hi][step][0] / rows[lo][step][0]:.2f} |")
    print(
        "\nprepared episodes: "
        + ", ".join(f"{rows[n]['episodes_out']} of {n}" for n in args.sizes)
        + "; raw data: "
        + ", ".join(f"{rows[n]['raw_mb']:.0f} MB" for n in args.sizes)
    )


if __name__ == "__main__":
    main()
