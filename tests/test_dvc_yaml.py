"""dvc.yaml declares what each stage really runs: its code deps are generated from the stage script's import
closure (``kw deps``, kw.tools.deps), so a code change reruns exactly the stages it can affect."""

import ast
from pathlib import Path

import pytest
import yaml

from kw.training.sources import code_files
from kw.tools.deps import code_deps, rewrite_dvc_yaml, stage_definition, sync_dvc_yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
STAGES = {
    name: stage_definition(spec) for name, spec in yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"].items()
}


def test_subpackage_init_files_hold_no_code():
    # they are imported by every stage but not listed as deps: only docstrings and constants belong there
    for init in set(SRC.rglob("__init__.py")) - {SRC / "kw" / "__init__.py"}:
        body = ast.parse(init.read_text()).body
        assert all(isinstance(n, (ast.Expr, ast.Assign)) and isinstance(n.value, ast.Constant) for n in body), init


def test_every_stage_depends_on_the_root_package_which_caps_the_cpu_kernels():
    for stage, spec in STAGES.items():
        assert "src/kw/__init__.py" in spec["deps"], stage


def test_dvc_yaml_code_deps_are_the_generated_ones():
    assert sync_dvc_yaml(ROOT, check=True), "dvc.yaml's code deps are stale: run `kw deps`"


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_every_imported_module_is_covered_by_a_dep(stage):
    spec = STAGES[stage]
    script = ROOT / spec["cmd"].split()[1]
    deps = {ROOT / d for d in spec["deps"]}
    assert script in deps
    needed = code_files(script, SRC)
    missing = sorted(str(p.relative_to(ROOT)) for p in needed if p not in deps and not deps & set(p.parents))
    assert not missing, f"{stage}: not covered by its deps: {missing}"


def test_no_stage_depends_on_code_it_does_not_import():
    for stage, spec in STAGES.items():
        code = {d for d in spec["deps"] if d.startswith("src/")}
        needed = code_files(ROOT / spec["cmd"].split()[1], SRC)
        for dep in code:
            path = ROOT / dep
            files = set(path.rglob("*.py")) - set(path.rglob("__init__.py")) if path.is_dir() else {path}
            assert files <= needed, f"{stage}: {dep} holds files it never imports: {sorted(files - needed)}"


def test_whole_packages_collapse_to_their_folder(tmp_path):
    src = tmp_path / "src" / "kw"
    for rel, text in {"a/x.py": "", "a/y.py": "", "b/z.py": "", "b/w.py": "", "c.py": ""}.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_text(text)
    script = tmp_path / "stages" / "s.py"
    script.parent.mkdir()
    script.write_text("from kw.a.x import f\nfrom kw.a import y\nfrom kw.b.z import g\n\ndef h():\n    import kw.c\n")
    assert code_deps(script, tmp_path) == ["stages/s.py", "src/kw/a", "src/kw/b/z.py", "src/kw/c.py"]


def test_rewrite_replaces_only_code_deps():
    text = (
        "stages:\n  one:\n    cmd: python stages/one.py\n    deps:\n      - stages/one.py\n      - src/kw/old.py\n"
        "      - data/raw\n    outs:\n      - data/x\n"
    )
    new = rewrite_dvc_yaml(text, {"one": ["stages/one.py", "src/kw/new"]})
    assert new == (
        "stages:\n  one:\n    cmd: python stages/one.py\n    deps:\n      - stages/one.py\n"
        "      - src/kw/new\n      - data/raw\n    outs:\n      - data/x\n"
    )


def test_dvc_ignores_python_byte_code_in_the_source_folders_stages_depend_on():
    """A stage's code deps are whole folders (``src/kw/generator``); the ``__pycache__`` Python leaves in them must
    not enter their hashes, or a clone where Python wrote other byte code sees every such stage as changed."""
    import subprocess
    import sys

    dvc = Path(sys.executable).with_name("dvc")
    paths = ["src/kw/generator/__pycache__/model.cpython-311.pyc", "src/kw/data/stray.pyc", "src/kw/data/prepare.py"]
    out = subprocess.run([str(dvc), "check-ignore", *paths], cwd=ROOT, capture_output=True, text=True).stdout
    assert out.split() == paths[:2]
