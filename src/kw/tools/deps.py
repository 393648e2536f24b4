"""DVC code deps from import closures: a stage depends on its script and on exactly the ``kw`` source files the
script imports, directly or through other ``kw`` modules (a lazy import inside a function counts too).

``kw deps`` writes them into ``dvc.yaml`` (``--check``: exit 1 when they are out of date; a test runs it), so a code
edit reruns exactly the stages it can affect and the list is never kept by hand. Where a stage imports every file
of a package folder, the folder is listed instead of its files. Data deps (``data/...``) are left as written.
Subpackage ``__init__.py`` files hold only docstrings (tested), so they are not deps; the root package's
caps the CPU kernels (:mod:`kw`), so every stage depends on it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List

import yaml

from kw.errors import InputError
from kw.training.sources import code_files

CODE_PREFIXES = ("stages/", "src/kw/")


def code_deps(script: Path, root: Path) -> List[str]:
    """``script`` and its closure as repository-relative paths, whole package folders collapsed."""
    src = root / "src"
    files = code_files(script, src)
    deps = set(files)
    for package in sorted({p.parent for p in files}, key=lambda p: len(p.parts)):
        members = {p for p in package.rglob("*.py") if p.name != "__init__.py"}
        if package != src / "kw" and members and members <= files:
            deps = {d for d in deps if package not in d.parents} | {package}
    collapsed = {d for d in deps if not any(parent in deps for parent in d.parents)}
    return [str(script.relative_to(root))] + sorted(str(d.relative_to(root)) for d in collapsed)


def stage_definition(spec: dict) -> dict:
    """A ``dvc.yaml`` stage's own fields (``cmd``, ``deps``, ...): those under ``do`` for a ``foreach`` stage."""
    return spec.get("do", spec)


def expected_deps(root: Path) -> Dict[str, List[str]]:
    """Per stage of ``root/dvc.yaml``: its code deps, as :func:`code_deps` computes them."""
    stages = yaml.safe_load((root / "dvc.yaml").read_text(encoding="utf-8"))["stages"]
    return {name: code_deps(root / stage_definition(spec)["cmd"].split()[1], root) for name, spec in stages.items()}


def rewrite_dvc_yaml(text: str, deps: Dict[str, List[str]]) -> str:
    """``dvc.yaml`` text with each stage's code deps (entries under ``stages/`` or ``src/kw/``) replaced by
    ``deps[stage]``; comments, data deps and everything else stay as they are."""
    out, stage, in_deps, indent = [], None, False, ""
    for line in text.splitlines(keepends=True):
        stripped = line.strip()
        if line.startswith("  ") and not line.startswith("   ") and stripped.endswith(":"):
            stage, in_deps = stripped[:-1], False
        elif stripped == "deps:" and stage is not None:
            in_deps, indent = True, line[: len(line) - len(line.lstrip())] + "  "
            out.append(line)
            out.extend(f"{indent}- {d}\n" for d in deps.get(stage, []))
            continue
        elif in_deps and not stripped.startswith("- "):
            in_deps = False
        if in_deps and stripped[2:].startswith(CODE_PREFIXES):
            continue
        out.append(line)
    return "".join(out)


def sync_dvc_yaml(root: Path, check: bool) -> bool:
    """Bring ``root/dvc.yaml``'s code deps up to date (or, with ``check``, only compare); True if it was."""
    path = root / "dvc.yaml"
    if not path.is_file():
        raise InputError(f"{path}: not found (run from the repository root)")
    text = path.read_text(encoding="utf-8")
    new = rewrite_dvc_yaml(text, expected_deps(root))
    if new == text:
        return True
    if not check:
        path.write_text(new, encoding="utf-8")
    return False
