"""Faults survived: SIGKILL each long stage mid-way, rerun, and end where an uninterrupted run ends.

A fresh smoke copy is built stage by stage; before each step ``KW_KILL_AT`` names a fault point (``kw.faults``),
so ``dvc repro <stage>`` dies there, dvc and stage together (SIGKILL to the process group, as on a lost node).
After every kill: the exit is the kill, and an output of the stage that exists is complete (it equals what the
finished pipeline has); the rest are absent. The next
``dvc repro`` completes the killed stage, the training stages resume from their last checkpoint, nothing is left
beside the outputs, and ``dvc status`` is clean. Finally the artifacts equal those of the session's
uninterrupted smoke run byte for byte (determinism across two runs from scratch, and resume == no interruption),
and the metrics agree except the measured times.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import REPO, ran
from kw.io import file_digest
from kw.tools.deps import stage_definition
from kw.tools.smoke_copy import GIT_ENV, make_smoke_copy, run

pytestmark = pytest.mark.e2e

# (dvc repro target, KW_KILL_AT): where each stage dies.
KILLS = [
    ("simulate", "simulate.task#2"),  # half-way through the task files
    ("simulate", "io.rename:raw"),  # every file written, not yet renamed into place
    ("prepare", "prepare.episode#4"),
    ("keyframes", "keyframes.split#1"),
    ("train_vae", "train_vae.checkpoint#1"),  # after the first checkpoint: the rerun resumes from it
    ("train_gap", "train_gap.checkpoint#1"),
    ("train_interp", "train_interp.checkpoint_rename#1"),  # a checkpoint complete under its temporary name
    ("train_interp", "train_interp.checkpoint#1"),
    ("train_generator", "train_generator.checkpoint#1"),
    ("rollout", "rollout.batch#1"),
    ("evaluate", "io.rename:eval.json"),
    ("report", "io.rename:index.html"),  # the videos in place, the page not yet
]
RESUMED_FROM = {"train_vae": 2, "train_gap": 3, "train_interp": 3, "train_generator": 2}  # the smoke loop configs
TIMING = re.compile(r"time|seconds|_per_|speed")  # measured, not computed: may differ between runs


def _repro_killed(repo: Path, target: str, point: str) -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        **GIT_ENV,
        "KW_KILL_AT": point,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
    }
    # a session of its own: the fault kills dvc's whole process group, not pytest
    return subprocess.run(
        ["dvc", "repro", target], cwd=repo, env=env, capture_output=True, text=True, start_new_session=True, timeout=600
    )


def _outs(stage: str) -> list:
    spec = stage_definition(yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"][stage])
    outs = [next(iter(o)) if isinstance(o, dict) else o for o in spec.get("outs", []) + spec.get("metrics", [])]
    return [o.replace("${item}", "data/raw") for o in outs]  # simulate's foreach item (data.simulate_stages)


def _debris(repo: Path) -> list:
    return [
        str(p.relative_to(repo))
        for p in repo.rglob("*")
        if re.search(r"\.(tmp|old)-\d+$|\.tmp$", p.name) and ".dvc" not in p.parts and ".git" not in p.parts
    ]


def _lock_hashes(lock_file: Path) -> dict:
    stages = yaml.safe_load(lock_file.read_text())["stages"]
    return {o["path"]: o["md5"] for s in stages.values() for o in s.get("outs", [])}


@pytest.fixture(scope="module")
def killed_and_rerun(tmp_path_factory):
    """Returns the repo, the final `dvc repro` and, per kill, the digests of the outputs present right after it."""
    repo = make_smoke_copy(REPO, tmp_path_factory.mktemp("faults"))
    present = {}
    for target, point in KILLS:
        proc = _repro_killed(repo, target, point)
        assert proc.returncode == -signal.SIGKILL, (
            target,
            point,
            proc.returncode,
            proc.stdout[-2000:],
            proc.stderr[-2000:],
        )
        for out in _outs(target):
            if (repo / out).exists() and not out.startswith("checkpoints/"):
                if out.startswith(("metrics/", "dvclive/")):  # measured times / live values: complete JSON
                    json.loads((repo / out).read_text())
                else:
                    present[(point, out)] = file_digest(repo / out)
    final = run(["dvc", "repro"], repo)
    return repo, final, present


def test_every_kill_point_was_hit(killed_and_rerun):
    repo, final, _ = killed_and_rerun
    assert {t for t, _ in KILLS} == set(yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"])  # every stage
    assert ran(final) == {"report"}  # every earlier stage was completed by the next step's repro


def test_training_resumed_from_its_checkpoint(killed_and_rerun):
    repo, _, _ = killed_and_rerun
    for stage, step in RESUMED_FROM.items():
        record = json.loads((repo / "checkpoints" / stage / "run.json").read_text())
        assert record["resumed_from"] == step, (stage, record)


def test_nothing_half_written_or_left_behind_and_status_clean(killed_and_rerun):
    repo, _, present = killed_and_rerun
    # an output that existed right after a kill was complete: it is what the finished pipeline has
    assert {key: digest for key, digest in present.items() if file_digest(repo / key[1]) != digest} == {}
    assert _debris(repo) == []
    assert run(["dvc", "status"], repo).stdout.strip().endswith("up to date.")
    assert run(["dvc", "repro"], repo).stdout.count("Running stage") == 0


def test_artifacts_equal_the_uninterrupted_run(killed_and_rerun, smoke_repo):
    repo, _, _ = killed_and_rerun
    clean = smoke_repo.parent / "snapshot"
    ours, theirs = _lock_hashes(repo / "dvc.lock"), _lock_hashes(clean / "dvc.lock")
    assert ours.keys() == theirs.keys()
    # rollout.h5, the evaluation tables and the metrics hold measured times beside computed values: compared below;
    # the report page shows the timing table (its videos and curves in reports/site are compared here)
    measured = ("data/rollout", "reports/evaluate", "metrics/", "reports/index.html")
    differ = sorted(p for p in ours if ours[p] != theirs[p] and not p.startswith(measured))
    assert differ == [], differ
    a, b = (pd.read_csv(r / "reports/evaluate/episodes.csv") for r in (repo, smoke_repo.parent / "snapshot"))
    computed = [c for c in a.columns if not TIMING.search(c)]
    assert list(a.columns) == list(b.columns) and len(computed) > 5
    pd.testing.assert_frame_equal(a[computed], b[computed])
    with h5py.File(repo / "data/rollout/rollout.h5") as a, h5py.File(clean / "data/rollout/rollout.h5") as b:
        assert a.keys() == b.keys()
        for key in a:
            if not key.startswith("time_"):
                assert np.array_equal(a[key][()], b[key][()]), key
    for path in sorted((clean / "metrics").glob("*.json")):
        x, y = json.loads(path.read_text()), json.loads((repo / "metrics" / path.name).read_text())
        assert x.keys() == y.keys()
        assert [k for k in x if x[k] != y[k] and not TIMING.search(k)] == [], path.name
