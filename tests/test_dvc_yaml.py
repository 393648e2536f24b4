"""dvc.yaml declares what each stage really runs: every ``kw`` module its script imports (transitively) is a dep,
so a code change reruns exactly the stages it can affect (and content hashes mean what they say)."""

import ast
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
STAGES = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def _module_file(name: str) -> Path | None:
    base = SRC.joinpath(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _imports(path: Path) -> set:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}  # `from kw.models import gap`
    return {n for n in names if n == "kw" or n.startswith("kw.")}


def closure(script: Path) -> set:
    """The ``kw`` source files ``script`` imports, directly or through other ``kw`` modules."""
    seen, todo = set(), [script]
    while todo:
        for name in _imports(todo.pop()):
            path = _module_file(name)
            if path and path not in seen:
                seen.add(path)
                todo.append(path)
    return seen


def test_package_init_files_hold_no_code():
    # they are imported by every stage but not listed as deps: only docstrings and constants belong there
    for init in SRC.rglob("__init__.py"):
        body = ast.parse(init.read_text()).body
        assert all(isinstance(n, (ast.Expr, ast.Assign)) and isinstance(n.value, ast.Constant) for n in body), init


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_every_imported_module_is_a_dep(stage):
    spec = STAGES[stage]
    script = ROOT / spec["cmd"].split()[1]
    deps = {ROOT / d for d in spec["deps"]}
    assert script in deps
    needed = {p for p in closure(script) if p.name != "__init__.py"}
    missing = sorted(str(p.relative_to(ROOT)) for p in needed - deps)
    assert not missing, f"{stage}: add to deps in dvc.yaml: {missing}"
