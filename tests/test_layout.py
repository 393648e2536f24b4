"""The test tree collects as one suite: pytest imports test modules and conftest files by basename (no
``__init__.py``), so two files of one name in different folders collide when the whole suite runs."""

import re
from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_test_modules_have_distinct_basenames_and_there_is_one_conftest():
    names = Counter(p.name for p in TESTS.rglob("*.py"))
    assert [n for n, c in names.items() if c > 1] == []
    assert [p.relative_to(TESTS).as_posix() for p in TESTS.rglob("conftest.py")] == ["conftest.py"]


SRC = TESTS.parent / "src" / "kw"
STAGES = TESTS.parent / "stages"
# the subpackage each stage's step lives in (a stage script imports from it; the core is open to all)
STAGE_PACKAGES = {
    "simulate": "simulation",
    "prepare": "data",
    "keyframes": "keyframes",
    "train_vae": "generator",
    "train_generator": "generator",
    "train_gap": "gaps",
    "train_interp": "interp",
    "rollout": "rollout",
    "evaluate": "evaluation",
    "report": "report",
}


def test_the_library_is_a_small_core_and_one_subpackage_per_step():
    top = sorted(p.name for p in SRC.glob("*.py"))
    assert len(top) <= 7, top
    packages = sorted(p.name for p in SRC.iterdir() if (p / "__init__.py").is_file())
    assert packages == [
        "data",
        "evaluation",
        "gaps",
        "generator",
        "interp",
        "keyframes",
        "readers",
        "report",
        "rollout",
        "simulation",
        "tools",
        "training",
        "visual",
    ]


def test_tests_mirror_the_library():
    folders = {p.name for p in TESTS.iterdir() if p.is_dir() and any(p.glob("test_*.py"))} - {"e2e"}
    packages = {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}
    assert folders <= packages and packages - folders == set(), (folders, packages)


def test_each_stage_script_imports_from_its_steps_subpackage():
    assert sorted(p.stem for p in STAGES.glob("*.py")) == sorted(STAGE_PACKAGES)
    for stage, package in STAGE_PACKAGES.items():
        text = (STAGES / f"{stage}.py").read_text()
        assert f"from kw.{package}." in text or f"from kw.{package} import" in text, stage


def test_no_module_reads_another_modules_private_handle():
    # the prepared split's HDF5 handle is PreparedDataset's own; everyone else uses its methods
    offenders = [
        str(p.relative_to(SRC))
        for p in SRC.rglob("*.py")
        if p.name != "prepared_split.py" and re.search(r"\._f\b", p.read_text())
    ]
    assert offenders == []


def test_local_weights_are_ignored_by_git():
    """``weights/`` holds tens of GB of checkpoints (params point there); git status and kw smoke-copy skip them."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run(
        ["git", "check-ignore", "-q", "weights/CogVideoX1.5-5B-I2V/transformer/x.safetensors"],
        cwd=root,
        capture_output=True,
    )
    assert out.returncode == 0


def test_benchmarks_readme_indexes_every_script():
    """benchmarks/README.md names each script once, in a table of its kind, and names no script that is gone."""
    import re

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    index = (bench / "README.md").read_text()
    scripts = {p.name for p in bench.iterdir() if p.suffix in (".py", ".sh")}
    named = re.findall(r"^\| `([\w.]+\.(?:py|sh))` \|", index, flags=re.M)
    assert sorted(named) == sorted(scripts), set(scripts) ^ set(named)
