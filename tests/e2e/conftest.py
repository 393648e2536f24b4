"""The session's clean smoke run, shared by the end-to-end tests (one `dvc repro` from scratch)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from kw.smoke_copy import make_smoke_copy, run
from smoke import ALL_STAGES, ran  # tests/e2e/smoke.py (pytest puts this folder on sys.path)

REPO = Path(__file__).resolve().parents[2]

SNAPSHOT = ("dvc.lock", "metrics", "data/rollout/rollout.h5", "reports/evaluate/episodes.csv")  # kept as they were right after the first repro


@pytest.fixture(scope="session")
def smoke_repo(tmp_path_factory) -> Path:
    """A git + DVC copy of the working tree whose default profile is smoke, after one `dvc repro`. Tests may
    change it afterwards (exp runs, commits); ``<repo>/../snapshot`` keeps the first run's lock and metrics."""
    repo = make_smoke_copy(REPO, tmp_path_factory.mktemp("repo"))
    first = run(["dvc", "repro"], repo)
    assert ran(first) == ALL_STAGES, first.stdout
    snapshot = repo.parent / "snapshot"
    for rel in SNAPSHOT:
        (snapshot / rel).parent.mkdir(parents=True, exist_ok=True)
        copy = shutil.copytree if (repo / rel).is_dir() else shutil.copy2
        copy(repo / rel, snapshot / rel)
    return repo
