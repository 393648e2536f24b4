"""The ``kw`` source files a script imports, and their digest.

One definition of "the code a stage runs", used twice: ``kw deps`` (:mod:`kw.tools.deps`) writes it into
``dvc.yaml`` as the stage's code deps, and a training checkpoint's fingerprint (:mod:`kw.training.run`) hashes it,
so a checkpoint is resumed exactly when DVC sees the stage's code unchanged. Imports are read from the source with
``ast``, not executed: a lazy import inside a function counts as much as one at the top.
"""

from __future__ import annotations

import ast
import hashlib
from pathlib import Path
from typing import Iterable, Set


def module_file(src: Path, name: str) -> Path | None:
    """The file of dotted module ``name`` under ``src`` (``src/kw/a.py`` or ``src/kw/a/__init__.py``), if any."""
    base = src.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def imported_modules(path: Path) -> Set[str]:
    """Dotted ``kw`` names a Python file imports (``from kw.a import b`` yields ``kw.a`` and ``kw.a.b``)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return {n for n in names if n == "kw" or n.startswith("kw.")}


def closure(script: Path, src: Path) -> Set[Path]:
    """The ``kw`` source files under ``src`` that ``script`` imports, directly or transitively."""
    seen, todo = set(), [script]
    while todo:
        for name in imported_modules(todo.pop()):
            path = module_file(src, name)
            if path and path not in seen:
                seen.add(path)
                todo.append(path)
    return seen


def files_digest(files: Iterable[Path], root: Path) -> str:
    """MD5 over ``files`` in sorted order, each named by its path relative to ``root`` (so a moved file counts as
    changed) and followed by its bytes."""
    digest = hashlib.md5()
    for path in sorted(files):
        digest.update(str(path.relative_to(root) if path.is_relative_to(root) else path.name).encode() + b"\0")
        digest.update(path.read_bytes())
    return digest.hexdigest()


def code_files(script: Path, src: Path) -> Set[Path]:
    """The ``kw`` files under ``src`` a stage's ``script`` runs: its import closure, with the root package's
    ``__init__.py`` (every ``kw`` import runs it, and it caps the CPU kernels: :mod:`kw`) and without the
    subpackages' (docstrings only, tested). Empty when ``script`` imports no ``kw`` module."""
    traced = closure(script, src)
    if not traced:
        return set()
    root_init = src / "kw" / "__init__.py"
    return {p for p in traced if p.name != "__init__.py"} | ({root_init} if root_init.is_file() else set())


def script_sources(script: Path, src: Path) -> Set[Path]:
    """``script`` and its :func:`code_files`: the files of the stage's code deps. Empty when ``script`` is not a
    file or imports no ``kw`` module."""
    files = code_files(script, src) if script.is_file() else set()
    return {script.resolve()} | files if files else set()


def script_code_digest(script: Path | None, src: Path) -> str:
    """Digest of :func:`script_sources`. Without a traceable script (``pytest``, an interactive session), of every
    ``.py`` file of the package: a process whose entry point imports no ``kw`` module is taken to depend on all."""
    files = script_sources(script, src) if script is not None else set()
    return files_digest(files or (src / "kw").rglob("*.py"), src)
