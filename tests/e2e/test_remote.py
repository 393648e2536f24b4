"""A team shares artifacts through a DVC remote: `dvc push` from one clone, `dvc pull` into another, and
`dvc repro` there runs nothing (a local folder here; S3/SSH remotes work the same, see the README)."""

from __future__ import annotations

import pytest

from kw.io import file_digest
from kw.tools.smoke_copy import run
from conftest import ran

pytestmark = pytest.mark.e2e


def test_push_then_pull_into_a_fresh_clone_reproduces_nothing(smoke_repo, tmp_path):
    repo = smoke_repo
    run(["dvc", "repro"], repo)  # whatever earlier tests left, the workspace matches its lock
    run(["dvc", "remote", "add", "-d", "team", str(tmp_path / "remote")], repo)
    run(["git", "add", "-A"], repo)
    run(["git", "commit", "-qm", "share the pipeline state", "--allow-empty"], repo)
    run(["dvc", "push"], repo)

    clone = tmp_path / "clone"
    run(["git", "clone", "-q", str(repo), str(clone)], tmp_path)
    assert not (clone / "models").exists()  # only git's files: the artifacts come from the remote
    run(["dvc", "pull"], clone)
    assert ran(run(["dvc", "repro"], clone)) == set()
    assert run(["dvc", "status"], clone).stdout.strip().endswith("up to date.")
    for rel in ("data/prepared", "data/keyframes", "models/generator", "data/rollout", "metrics/eval.json"):
        assert file_digest(clone / rel) == file_digest(repo / rel), rel
