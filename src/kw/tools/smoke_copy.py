"""A throw-away git + DVC copy of this working tree whose default profile is ``smoke`` (for the end-to-end tests
and CI's metric check) or another (``full_dry`` for the full-shape dry run): every tracked or untracked, not ignored
file is copied, ``params.yaml`` recomposed."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

GIT_ENV = {
    "GIT_AUTHOR_NAME": "kw-test",
    "GIT_AUTHOR_EMAIL": "kw@test",
    "GIT_COMMITTER_NAME": "kw-test",
    "GIT_COMMITTER_EMAIL": "kw@test",
}


def run(args, cwd, check: bool = True) -> subprocess.CompletedProcess:
    """Run a command with this interpreter's bin folder first on PATH (dvc stages call ``python``)."""
    env = {**os.environ, **GIT_ENV, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise RuntimeError(f"{args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def make_smoke_copy(source: str | Path, dest: str | Path, profile: str = "smoke") -> Path:
    source, dest = Path(source), Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    listed = run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], source).stdout.split()
    for rel in listed:
        src = source / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    config = dest / "conf" / "config.yaml"
    config.write_text(config.read_text().replace("- profile: tiny", f"- profile: {profile}"))
    run(
        [sys.executable, "-m", "kw.tools.cli", "params", "--config-dir", str(dest / "conf"), "--output", "params.yaml"],
        dest,
    )
    run(["git", "init", "-q"], dest)
    run(["git", "add", "-A"], dest)
    run(["git", "commit", "-qm", "smoke copy"], dest)
    return dest
