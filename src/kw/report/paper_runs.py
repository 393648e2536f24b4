"""The paper's experiments as ``dvc exp run`` variants of the one pipeline (paper section 4): KeyWorld-10/20/40
(RDP key frames at 10/20/40%), Uniform-20 (the ablation) and frame-to-frame (``keyframe_ratio=1.0``).

:func:`run_variants` runs each with ``dvc exp run -n <name> -S ...`` (DVC reruns only what a variant invalidates),
keeps its metrics, per-episode table and a few rollout videos under ``reports/paper/runs/<name>/`` and leaves the
workspace on its own (default) variant afterwards. The videos (``videos.npz``) are git-ignored: the page's MP4s are
made from them, and ``make paper`` remakes them.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Sequence

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class Variant:
    name: str
    overrides: Sequence[str]


VARIANTS = (
    Variant("keyworld-20", ("keyframe_ratio=0.2", "keyframes.selection=rdp")),
    Variant("keyworld-10", ("keyframe_ratio=0.1", "keyframes.selection=rdp")),
    Variant("keyworld-40", ("keyframe_ratio=0.4", "keyframes.selection=rdp")),
    Variant("uniform-20", ("keyframe_ratio=0.2", "keyframes.selection=uniform")),
    Variant("frame-to-frame", ("keyframe_ratio=1.0", "keyframes.selection=rdp")),
)
RUNS = Path("reports/paper/runs")
STRIPS = 3  # episodes shown as frame strips (the first of the rollout)
VIDEOS_PER_SUITE = 1  # episodes per suite kept as videos for index.html


def run_variants(repo: str | Path, variants: Sequence[Variant] = VARIANTS, extra: Sequence[str] = (),
                 dvc: str = "dvc") -> None:
    """``dvc exp run`` each variant in turn; keep its metrics, episode table and rollout videos. The workspace is
    left as it was found: its params, lock, metrics and plots are put back and ``dvc checkout`` restores the
    outputs they name (from DVC's cache, where the experiments left them)."""
    repo = Path(repo)
    saved = workspace_files(repo)
    try:
        for v in variants:
            run_variant(repo, v, extra, dvc)
        (repo / RUNS / "machine.json").write_text(json.dumps(machine(repo), indent=2))
    finally:
        for rel, data in saved.items():
            (repo / rel).write_bytes(data)
        print("$ dvc checkout  (back to the workspace's own params and outputs)", flush=True)
        restored = subprocess.run([dvc, "checkout", "--quiet"], cwd=repo, capture_output=True, text=True)
        if restored.returncode:  # said, not raised: an exception here would hide the variant's own failure
            print(f"make paper: `dvc checkout` failed ({restored.returncode}); the workspace's outputs are not back on "
                  f"its params: {' '.join(restored.stderr.split())[:300]}", file=sys.stderr, flush=True)


def workspace_files(repo: Path) -> Dict[str, bytes]:
    """What ``dvc exp run`` rewrites in place and DVC's cache does not keep: params, lock, metrics and the training
    stages' DVCLive folders (their metrics and curves)."""
    rels = ["params.yaml", "dvc.lock"] + [str(p.relative_to(repo)) for folder in ("metrics", "dvclive")
                                          for p in sorted((repo / folder).rglob("*")) if p.is_file()]
    return {rel: (repo / rel).read_bytes() for rel in rels if (repo / rel).is_file()}


def run_variant(repo: Path, v: Variant, extra: Sequence[str] = (), dvc: str = "dvc") -> None:
    """One ``dvc exp run``; its metrics, episode table and three rollout videos go to ``reports/paper/runs/<name>``."""
    import h5py

    subprocess.run([dvc, "exp", "remove", v.name], cwd=repo, capture_output=True)  # a rerun replaces it
    args = [dvc, "exp", "run", "-n", v.name]
    for o in (*v.overrides, *extra):
        args += ["-S", o]
    print("$", " ".join(args), flush=True)
    subprocess.run(args, cwd=repo, check=True)
    out = repo / RUNS / v.name
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(repo / "metrics" / "eval.json", out / "eval.json")
    shutil.copy2(repo / "metrics" / "timing.json", out / "timing.json")
    shutil.copy2(repo / "reports" / "evaluate" / "episodes.csv", out / "episodes.csv")
    from kw.data.prepared_split import PreparedDataset
    from kw.report.site import episodes_per_suite

    with h5py.File(repo / "data" / "rollout" / "rollout.h5", "r") as f:  # videos for the strips and the page
        episodes = f["episode"][()]
        with PreparedDataset(repo / "data" / "prepared" / "eval.h5") as ds:
            suite_of = ds.column("suite")
        per_suite = episodes_per_suite([suite_of[int(e)] for e in episodes], VIDEOS_PER_SUITE)
        keep = sorted(set(range(min(STRIPS, len(episodes)))) | {i for rows in per_suite.values() for i in rows})
        np.savez_compressed(out / "videos.npz", keyworld=f["keyworld"][keep], oracle=f["oracle"][keep],
                            gaps=f["gaps"][keep], episode=episodes[keep])


def machine(repo: str | Path = ".") -> dict:
    import yaml

    params = yaml.safe_load((Path(repo) / "params.yaml").read_text())
    try:
        import torch

        device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "CPU"
    except Exception:  # pragma: no cover - torch is a dependency
        device = "CPU"
    return {"profile": params.get("profile"), "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, "
            f"{os.cpu_count()} cores", "device": device, "python": platform.python_version()}


def load_runs(runs: Path) -> Dict[str, dict]:
    return {p.name: {"metrics": {**json.loads((p / "eval.json").read_text()), **(  # times: their own file
                        json.loads((p / "timing.json").read_text()) if (p / "timing.json").is_file() else {})},
                     "episodes": pd.read_csv(p / "episodes.csv")}
            for p in sorted(runs.iterdir()) if (p / "eval.json").is_file()}
