"""Beyond one machine: a team shares artifacts, the run cache and experiments through a DVC remote served by a real
``sshd`` (``tests/sshd_server.py``, through ``dvc-ssh``) and a git remote (a bare repository).

- ``dvc push --run-cache`` from one clone; a fresh clone pulls, ``dvc repro`` there runs no stage, and
  ``kw predict`` works on the pulled models. A variant the first clone ran comes back from the run cache.
- ``dvc exp push`` / ``dvc exp pull`` move a named experiment between two clones, and ``kw predict --exp`` runs it.
"""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from conftest import ran
from kw.io import file_digest
from kw.tools.smoke_copy import run
from sshd_server import start_sshd

pytestmark = pytest.mark.e2e
SHARED = ("data/prepared", "data/keyframes", "models/generator", "models/interp", "data/rollout", "metrics/eval.json")


@pytest.fixture
def ssh_server(tmp_path, monkeypatch):
    server = start_sshd(tmp_path / "sshd")
    monkeypatch.setenv("HOME", str(server.home))  # the client's key and known_hosts, not the user's own
    yield server
    server.stop()


def _use_remote(repo, server, store) -> None:
    """The team's remote in the committed config; the key is each machine's own (``.dvc/config.local``)."""
    run(["dvc", "remote", "add", "-f", "-d", "team", server.url(store)], repo)
    run(["dvc", "remote", "modify", "--local", "team", "keyfile", str(server.keyfile)], repo)


def _on_the_profiles_params(repo) -> None:
    """The workspace on its profile's own params, as ``dvc exp run -S`` composes them (an earlier test may have
    left a variant applied), and its outputs matching them."""
    run([sys.executable, "-m", "kw.tools.cli", "params", "--output", "params.yaml"], repo)
    run(["dvc", "repro"], repo)


def _predict(cwd, out, *extra) -> dict:
    cv2.imwrite(str(out.parent / "first.png"), np.full((32, 32, 3), 128, np.uint8))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "kw.tools.cli",
            "predict",
            "--image",
            str(out.parent / "first.png"),
            "--instruction",
            "put the red cube on the pink plate",
            "--output",
            str(out),
            *extra,
        ],
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "video.mp4").stat().st_size > 0
    return json.loads((out / "prediction.json").read_text())


def test_a_fresh_clone_reproduces_from_the_ssh_remote_without_recomputing(smoke_repo, ssh_server, tmp_path):
    repo, store = smoke_repo, tmp_path / "store"
    _on_the_profiles_params(repo)
    _use_remote(repo, ssh_server, store)
    run(["git", "add", "-A"], repo)
    run(["git", "commit", "-qm", "share the pipeline through the team remote", "--allow-empty"], repo)
    run(["dvc", "push"], repo)
    # a variant this clone ran: its outputs and its stage runs (the run cache) go to the remote too
    variant = ["-S", "rollout.num_inference_steps=3"]
    run(["dvc", "exp", "run", "-n", "sampling-3", *variant], repo)
    run(["dvc", "push", "--run-cache"], repo)
    run(["git", "reset", "-q", "--hard"], repo)  # the workspace back on the committed pipeline
    run(["dvc", "checkout", "--force"], repo)
    assert any(p.is_file() for p in (store / "runs").rglob("*")), "no run cache on the remote"
    assert "Accepted publickey" in (tmp_path / "sshd" / "sshd.log").read_text()  # through the real server

    clone = tmp_path / "clone"
    run(["git", "clone", "-q", str(repo), str(clone)], tmp_path)
    assert not (clone / "models").exists()  # only git's files: the artifacts come from the remote
    run(["dvc", "remote", "modify", "--local", "team", "keyfile", str(ssh_server.keyfile)], clone)
    run(["dvc", "pull", "--run-cache"], clone)
    assert ran(run(["dvc", "repro"], clone)) == set()
    assert run(["dvc", "status"], clone).stdout.strip().endswith("up to date.")
    for rel in SHARED:
        assert file_digest(clone / rel) == file_digest(repo / rel), rel
    record = _predict(clone, tmp_path / "predicted")  # the pulled models, in the clone's own workspace
    assert record["keyframes"] == json.loads((repo / "models" / "generator" / "meta.json").read_text())["keyframes"]

    # the colleague asks for the variant the first clone ran: the rollout (and the report) come back from the run
    # cache instead of being sampled again; only evaluate runs (its metrics are committed to git, uncached, and
    # DVC's run cache does not restore a stage with uncached outputs)
    again = run(["dvc", "exp", "run", "--pull", "-n", "sampling-3-again", *variant], clone)
    for stage in ("rollout", "report"):
        assert f"Stage '{stage}' is cached - skipping run, checking out outputs" in again.stdout, again.stdout
    assert ran(again) == {"evaluate"}, again.stdout


def test_an_experiment_moves_between_clones_with_exp_push_and_pull(smoke_repo, ssh_server, tmp_path):
    repo, store, origin = smoke_repo, tmp_path / "store", tmp_path / "origin.git"
    _on_the_profiles_params(repo)
    run(["git", "init", "-q", "--bare", str(origin)], tmp_path)
    _use_remote(repo, ssh_server, store)
    run(["git", "add", "-A"], repo)
    run(["git", "commit", "-qm", "share through the team remote", "--allow-empty"], repo)
    run(["git", "remote", "remove", "origin"], repo, check=False)  # the smoke copy has none; a rerun might
    run(["git", "remote", "add", "origin", str(origin)], repo)
    run(["git", "push", "-q", "origin", "HEAD:main"], repo)
    # an experiment that changes sampling only (it reruns at most rollout, evaluate and report), in a temporary copy
    exp = run(["dvc", "exp", "run", "--temp", "-n", "four-steps", "-S", "rollout.num_inference_steps=4"], repo)
    assert ran(exp) <= {"rollout", "evaluate", "report"}, exp.stdout  # (or fewer, restored from the run cache)
    run(["dvc", "exp", "push", "origin", "four-steps"], repo)  # the ref to git, its outputs to the DVC remote

    other = tmp_path / "other"
    run(["git", "clone", "-q", "-b", "main", str(origin), str(other)], tmp_path)
    run(["dvc", "remote", "modify", "--local", "team", "keyfile", str(ssh_server.keyfile)], other)
    assert "four-steps" not in run(["dvc", "exp", "list"], other).stdout
    run(["dvc", "exp", "pull", "origin", "four-steps"], other)
    assert "four-steps" in run(["dvc", "exp", "list"], other).stdout
    record = _predict(other, tmp_path / "predicted", "--exp", "four-steps")
    assert record["experiment"] == "four-steps" and len(record["experiment_commit"]) == 40
    assert not (other / "models").exists()  # its models came from the experiment, not a workspace
