"""kw.training.sources: the files a script's code is, and their digest (the training fingerprint's code part)."""

import shutil
from pathlib import Path

import yaml

from kw.training.sources import closure, script_code_digest, script_sources
from kw.tools.deps import code_deps, stage_definition

ROOT = Path(__file__).resolve().parents[2]


def _package(root: Path) -> Path:
    """A package kw with a (imports b lazily), b, and c (imported by nobody); a script that imports kw.a."""
    (root / "src" / "kw").mkdir(parents=True)
    (root / "src" / "kw" / "__init__.py").write_text('"""kw."""\n')
    (root / "src" / "kw" / "a.py").write_text("def f():\n    from kw.b import g\n    return g()\n")
    (root / "src" / "kw" / "b.py").write_text("def g():\n    return 1\n")
    (root / "src" / "kw" / "c.py").write_text("X = 1\n")
    (root / "run.py").write_text("from kw.a import f\nf()\n")
    return root / "src"


def test_the_digest_covers_the_script_and_what_it_imports_lazily_or_not(tmp_path):
    src = _package(tmp_path)
    script = tmp_path / "run.py"
    assert script_sources(script, src) == {script, src / "kw" / "a.py", src / "kw" / "b.py"}
    before = script_code_digest(script, src)
    (src / "kw" / "c.py").write_text("X = 2\n")  # imported by nobody: the same code
    (src / "kw" / "__init__.py").write_text('"""kw, reworded."""\n')
    assert script_code_digest(script, src) == before
    for edited in (src / "kw" / "b.py", script):  # a lazy import's file, and the script itself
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
