"""kw.training.sources: the files a script's code is, and their digest (the training fingerprint's code part)."""

import shutil
from pathlib import Path

import yaml

from kw.training.sources import closure, script_code_digest, script_sources
from kw.tools.deps import code_deps, stage_definition

ROOT = Path(__file__).resolve().parents[2]


def _package(root: Path) -> Path:
    """A package kw with a (imports b lazily), b, and c (imported by nobody), and a subpackage p whose
    ``__init__.py`` holds a docstring; a script that imports kw.a and kw.p.d."""
    (root / "src" / "kw" / "p").mkdir(parents=True)
    (root / "src" / "kw" / "__init__.py").write_text('"""kw."""\n')
    (root / "src" / "kw" / "p" / "__init__.py").write_text('"""kw.p."""\n')
    (root / "src" / "kw" / "p" / "d.py").write_text("Y = 1\n")
    (root / "src" / "kw" / "a.py").write_text("def f():\n    from kw.b import g\n    return g()\n")
    (root / "src" / "kw" / "b.py").write_text("def g():\n    return 1\n")
    (root / "src" / "kw" / "c.py").write_text("X = 1\n")
    (root / "run.py").write_text("from kw.a import f\nfrom kw.p.d import Y\nf()\n")
    return root / "src"


def test_the_digest_covers_the_script_and_what_it_imports_lazily_or_not(tmp_path):
    src = _package(tmp_path)
    script = tmp_path / "run.py"
    # the root package's __init__ runs on every kw import (it caps the CPU kernels); a subpackage's is a docstring
    kw = src / "kw"
    assert script_sources(script, src) == {script, kw / "__init__.py", kw / "a.py", kw / "b.py", kw / "p" / "d.py"}
    before = script_code_digest(script, src)
    (kw / "c.py").write_text("X = 2\n")  # imported by nobody: the same code
    (kw / "p" / "__init__.py").write_text('"""kw.p, reworded."""\n')
    assert script_code_digest(script, src) == before
    for edited in (kw / "b.py", kw / "__init__.py", script):  # a lazy import's file, the root package, the script
        original = edited.read_text()
        edited.write_text(original + "# edited\n")
        assert script_code_digest(script, src) != before, edited
        edited.write_text(original)
        assert script_code_digest(script, src) == before


def test_a_process_without_a_traceable_script_depends_on_the_whole_package(tmp_path):
    src = _package(tmp_path)
    lone = tmp_path / "lone.py"
    lone.write_text("import os\n")
    assert script_sources(lone, src) == set()
    for script in (None, lone, tmp_path / "missing.py"):
        before = script_code_digest(script, src)
        (src / "kw" / "c.py").write_text(f"X = {id(script)}\n")
        assert script_code_digest(script, src) != before


def test_each_training_stage_hashes_exactly_its_dvc_code_deps(tmp_path):
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    for name in ("train_vae", "train_generator", "train_gap", "train_interp"):
        spec = stage_definition(stages[name])
        script = ROOT / spec["cmd"].split()[1]
        listed = set()
        for dep in code_deps(script, ROOT):
            path = ROOT / dep
            listed |= {p for p in path.rglob("*.py") if p.name != "__init__.py"} if path.is_dir() else {path}
        assert script_sources(script, ROOT / "src") == listed, name
        assert set(spec["deps"]) >= set(code_deps(script, ROOT)), name


def test_an_edit_outside_a_stages_imports_keeps_its_checkpoints(tmp_path):
    shutil.copytree(ROOT / "src" / "kw", tmp_path / "src" / "kw", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "stages", tmp_path / "stages", ignore=shutil.ignore_patterns("__pycache__"))
    src, script = tmp_path / "src", tmp_path / "stages" / "train_gap.py"
    assert src / "kw" / "report" / "paper.py" not in closure(script, src)
    before = script_code_digest(script, src)
    with (src / "kw" / "report" / "paper.py").open("a") as f:  # the report: not what train_gap runs
        f.write("# edited\n")
    assert script_code_digest(script, src) == before
    with (src / "kw" / "gaps" / "model.py").open("a") as f:
        f.write("# edited\n")
    assert script_code_digest(script, src) != before
