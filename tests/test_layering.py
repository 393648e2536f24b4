"""The library is layered like the pipeline: a subpackage imports only from its own layer's package, from layers
below it and from the core (``kw/*.py``), never from a step that runs after it. Lazy imports inside functions
count too. So a newcomer can read the tree bottom-up, and a change to the report cannot touch simulation."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "kw"
# lowest first; packages on one line are one layer and do not import each other
LAYERS = [
    {"visual"},  # contact sheets, videos: pictures any step may make
    {"readers"},  # raw formats: LIBERO HDF5, LeRobot
    {"data"},  # the source switch, prepare and the prepared format, camera conventions
    {"simulation"},  # the embedded source, written through the LIBERO writer
    {"keyframes"},
    {"training"},  # the one loop and the datasets it reads
    {"generator", "gaps", "interp"},  # the four models
    {"rollout"},
    {"evaluation"},
    {"report"},
    {"tools"},  # the CLI and developer tools: may use everything
]
LEVEL = {package: i for i, layer in enumerate(LAYERS) for package in layer}


def kw_imports(path: Path):
    """``(line, module)`` of every ``kw.*`` import of a file, at any depth."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name.startswith("kw."))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and node.module.startswith("kw"):
            if node.module == "kw":  # from kw import x: x is a module of the core or a subpackage
                yield from ((node.lineno, f"kw.{a.name}") for a in node.names)
            else:
                yield node.lineno, node.module


def package_of(module: str) -> str | None:
    """The subpackage a ``kw.*`` module belongs to, or None for the core's modules."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and (SRC / parts[1]).is_dir() else None


def climbs(path: Path) -> list:
    own = package_of(".".join(("kw", *path.relative_to(SRC).with_suffix("").parts)))
    found = []
    for line, module in kw_imports(path):
        target = package_of(module)
        if target is None or target == own:
            continue
        if own is None or LEVEL[target] >= LEVEL[own]:
            found.append(f"{path.relative_to(SRC)}:{line} imports {module}")
    return found


def test_every_subpackage_has_a_layer():
    packages = {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}
    assert packages == set(LEVEL)


@pytest.mark.parametrize("layer", LAYERS, ids=lambda layer: "+".join(sorted(layer)))
def test_no_import_climbs_to_a_later_step(layer):
    offenders = [c for package in layer for path in sorted((SRC / package).rglob("*.py")) for c in climbs(path)]
    assert offenders == []


def test_the_core_imports_no_subpackage():
    assert [c for path in sorted(SRC.glob("*.py")) for c in climbs(path)] == []


def test_a_climb_is_found(tmp_path, monkeypatch):
    """The check can fail: a keyframes module importing the report is reported, a lazy import included."""
    fake = SRC / "keyframes" / "_layering_probe.py"
    monkeypatch.setattr(
        Path,
        "read_text",
        lambda self, *a, **k: (
            "def f():\n    from kw.report.site import render\n" if self == fake else Path.read_bytes(self).decode()
        ),
    )
    assert climbs(fake) == ["keyframes/_layering_probe.py:2 imports kw.report.site"]


def training_imports(path: Path) -> list:
    """Imports of ``path`` from the training side: ``kw.training`` or any ``train`` module. ``kw.training.config``
    (``LoopConfig``, a dataclass the model config modules name for their stage sections) is not training code."""
    return [
        f"{path.relative_to(SRC)}:{line} imports {module}"
        for line, module in kw_imports(path)
        if (package_of(module) == "training" and module != "kw.training.config") or module.split(".")[-1] == "train"
    ]


def test_inference_needs_no_training_code():
    """The rollout stage and ``kw predict`` (everything in ``kw.rollout``) load and run the models without
    ``kw.training`` or a ``train.py``, directly or through a module they import from ``kw``."""
    seen, queue, found = set(), sorted((SRC / "rollout").rglob("*.py")), []
    while queue:
        path = queue.pop()
        if path in seen:
            continue
        seen.add(path)
        found += training_imports(path)
        for _, module in kw_imports(path):
            target = SRC.joinpath(*module.split(".")[1:])
            queue += [p for p in (target.with_suffix(".py"), target / "__init__.py") if p.is_file()]
    assert found == []


def test_a_training_import_is_found(monkeypatch):
    fake = SRC / "rollout" / "_layering_probe.py"
    monkeypatch.setattr(
        Path,
        "read_text",
        lambda self, *a, **k: (
            "def f():\n    from kw.generator.train import load_vae\n"
            if self == fake
            else Path.read_bytes(self).decode()
        ),
    )
    assert training_imports(fake) == ["rollout/_layering_probe.py:2 imports kw.generator.train"]
