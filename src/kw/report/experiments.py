"""A DVC experiment's trained models, fetched for ``kw predict --exp NAME`` without touching the workspace.

``dvc exp run -n NAME`` keeps each experiment as a git ref ``refs/exps/<baseline sha[:2]>/<baseline sha[2:]>/<NAME>``
(DVC's layout) whose commit holds that run's ``params.yaml`` and ``dvc.lock``; the outputs it names are in the
repository's DVC cache. :func:`fetch_experiment` resolves the name to that commit and copies its ``models/`` out
with ``dvc get <repo> models --rev <commit>`` (from the cache, or a remote), beside its ``params.yaml``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import List, Tuple

from kw.errors import InputError


def dvc_command() -> str:
    """The ``dvc`` installed beside this Python (the project's venv), else ``dvc`` on PATH."""
    beside = Path(sys.executable).parent / "dvc"
    return str(beside) if beside.is_file() else "dvc"


def _git(repo: Path, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True)
    if done.returncode:
        raise InputError(f"{repo}: git {' '.join(args)} failed: {' '.join(done.stderr.split())[:200]}")
    return done.stdout


def experiment_commits(repo: str | Path, name: str) -> List[str]:
    """The commits of the experiments called ``name`` in ``repo`` (every baseline)."""
    if subprocess.run(["git", "rev-parse", "--git-dir"], cwd=repo, capture_output=True).returncode:
        raise InputError(f"--exp={name}: {Path(repo).resolve()} is not a git repository (run kw in the project)")
    out = _git(Path(repo), "for-each-ref", "--format=%(objectname) %(refname)", "refs/exps/")
    return [
        sha for sha, ref in (line.split(" ", 1) for line in out.splitlines() if line) if ref.rsplit("/", 1)[-1] == name
    ]


def fetch_experiment(repo: str | Path, name: str, dest: str | Path) -> Tuple[Path, Path, str]:
    """``(models_dir, params_file, commit)`` of experiment ``name``, copied under ``dest``. One-line
    :class:`InputError` when there is no such experiment, several, or its models are not in the cache."""
    repo, dest = Path(repo), Path(dest)
    commits = experiment_commits(repo, name)
    if not commits:
        raise InputError(f"--exp={name}: no DVC experiment of that name in {repo} (see `dvc exp list --all-commits`)")
    if len(commits) > 1:
        raise InputError(
            f"--exp={name}: {len(commits)} experiments have that name "
            f"({', '.join(c[:7] for c in commits)}); remove the old ones (`dvc exp remove`) or rename"
        )
    commit = commits[0]
    dest.mkdir(parents=True, exist_ok=True)
    params = dest / "params.yaml"
    params.write_text(_git(repo, "show", f"{commit}:params.yaml"))
    got = subprocess.run(
        [dvc_command(), "get", str(repo), "models", "--rev", commit, "-o", str(dest / "models")],
        cwd=repo,
        capture_output=True,
        text=True,
    )
    if got.returncode:
        reason = " ".join(got.stderr.split())[:300]
        raise InputError(f"--exp={name}: its models (commit {commit[:7]}) could not be fetched: {reason}")
    return dest / "models", params, commit
