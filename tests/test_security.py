"""Security basics, checked on the source itself: no unpickling, no shell strings, params paths stay in the repo.

The scan walks the syntax tree of every project Python file (library, stages, benchmarks), so a new
``torch.load(path)`` or ``subprocess.run(cmd, shell=True)`` fails here with its file and line.
"""

import ast
from pathlib import Path

import pytest

from kw.config import structured
from kw.errors import InputError
from kw.gaps.config import GapModelConfig
from kw.generator.config import GeneratorConfig, TrainGeneratorConfig, VaeConfig
from kw.interp.config import FilmConfig
from kw.weights import check_param_path, load_pretrained, pretrained_folder, weights_file

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for d in ("src", "stages", "benchmarks") for p in (ROOT / d).rglob("*.py"))
UNSAFE_MODULES = {"pickle", "cPickle", "dill", "joblib", "marshal", "shelve"}
SUBPROCESS_CALLS = {"run", "Popen", "call", "check_call", "check_output"}


def _calls(tree: ast.AST):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            owner = getattr(func.value, "id", "") if isinstance(func, ast.Attribute) else ""
            yield node, owner, name


def _findings(path: Path, root: Path = ROOT) -> list:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    where = lambda node: f"{path.relative_to(root)}:{node.lineno}"  # noqa: E731
    found = []
    torch_names = {"torch"}  # local names bound to the torch module (``import torch as th``)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            found += [f"{where(node)}: imports {n}" for n in names if n.split(".")[0] in UNSAFE_MODULES]
        if isinstance(node, ast.Import):
            torch_names |= {a.asname for a in node.names if a.name == "torch" and a.asname}
        if isinstance(node, ast.ImportFrom) and node.module == "torch":
            # a bare ``load`` cannot be told from any other name at its call sites: refuse the import itself
            found += [f"{where(node)}: from torch import load (call torch.load(..., weights_only=True))"
                      for a in node.names if a.name == "load"]
    for node, owner, name in _calls(tree):
        keywords = {k.arg: k.value for k in node.keywords}
        if owner in torch_names and name == "load":
            flag = keywords.get("weights_only")
            if not (isinstance(flag, ast.Constant) and flag.value is True):
                found.append(f"{where(node)}: torch.load without weights_only=True")
        if name in ("eval", "exec") and isinstance(node.func, ast.Name):
            found.append(f"{where(node)}: {name}()")
        if owner == "os" and name in ("system", "popen"):
            found.append(f"{where(node)}: os.{name}")
        if owner == "subprocess" and name in SUBPROCESS_CALLS:
            shell = keywords.get("shell")
            if shell is not None and not (isinstance(shell, ast.Constant) and shell.value is False):
                found.append(f"{where(node)}: subprocess.{name} with shell=")
            if node.args and not isinstance(node.args[0], (ast.List, ast.Name, ast.Tuple)):
                found.append(f"{where(node)}: subprocess.{name} with a non-list command")
        if name == "load" and owner == "yaml":
            found.append(f"{where(node)}: yaml.load (use yaml.safe_load)")
    return found


def test_sources_are_scanned():
    assert len(SOURCES) > 30 and any(p.name == "rollout.py" for p in SOURCES)


def test_no_unpickling_shell_strings_or_eval_in_the_project():
    findings = [f for p in SOURCES for f in _findings(p)]
    assert findings == []


@pytest.mark.parametrize("bad", [
    "import pickle\n",
    "from torch import load\n",
    "from torch import load as read\nread('x.pt')\n",
    "import torch as th\nth.load('x.pt')\n",
    "import torch\ntorch.load('x.pt')\n",
    "import torch\ntorch.load('x.pt', weights_only=False)\n",
    "import subprocess\nsubprocess.run('dvc repro ' + name, shell=True)\n",
    "import subprocess\nsubprocess.run(f'dvc exp run -S {p}')\n",
    "import os\nos.system('rm -rf ' + d)\n",
    "import yaml\nyaml.load(text)\n",
])
def test_the_scan_catches_each_pattern(tmp_path, bad):
    path = tmp_path / "bad.py"
    path.write_text(bad)
    assert _findings(path, tmp_path), bad


def test_the_scan_accepts_a_safe_load_through_an_alias(tmp_path):
    path = tmp_path / "ok.py"
    path.write_text("import torch as th\nth.load('x.pt', weights_only=True)\nfrom torch import nn\n")
    assert _findings(path, tmp_path) == []


@pytest.mark.parametrize("value, ok", [
    ("", True), ("weights/CogVideoX1.5-5B-I2V", True), ("data/film.safetensors", True), ("/opt/ckpt/resnet-50", True),
    ("weights/../weights/x", True), ("../weights", False), ("weights/../../etc", False), ("models/x", False),
    ("src/kw", False), (".", False), ("~/.ssh", False),
])
def test_relative_param_paths_stay_in_the_repositorys_data_folders(value, ok):
    if ok:
        assert check_param_path("k", value) == value
    else:
        with pytest.raises(InputError, match=r"k=.*relative path must stay inside"):
            check_param_path("k", value)


@pytest.mark.parametrize("cls, key", [(GapModelConfig, "weights"), (FilmConfig, "weights"),
                                      (VaeConfig, "pretrained"), (GeneratorConfig, "pretrained")])
def test_every_weights_param_is_path_checked(cls, key):
    with pytest.raises(InputError, match=f"model.{key}='../outside'"):
        cls(**{key: "../outside"})


def test_the_section_is_named_in_the_message():
    with pytest.raises(InputError, match=r"^params.yaml: train_generator.model.pretrained='\.\./x'"):
        structured(TrainGeneratorConfig, {"model": {"pretrained": "../x"}}, "train_generator", "params.yaml")


def test_only_safetensors_folders_are_loaded(tmp_path):
    from transformers import ResNetConfig, ResNetModel

    ResNetModel(ResNetConfig(embedding_size=8, hidden_sizes=[8], depths=[1])).save_pretrained(tmp_path / "ok")
    assert isinstance(load_pretrained(ResNetModel, "k", tmp_path / "ok"), ResNetModel)
    (tmp_path / "pickled").mkdir()
    (tmp_path / "pickled" / "config.json").write_text((tmp_path / "ok" / "config.json").read_text())
    (tmp_path / "pickled" / "pytorch_model.bin").write_bytes(b"\x80\x04 a pickle, never opened")
    with pytest.raises(InputError, match=r"k=.*only pickle checkpoints \(pytorch_model.bin\)"):
        pretrained_folder("k", tmp_path / "pickled")
    (tmp_path / "noconfig").mkdir()
    with pytest.raises(InputError, match="no config.json"):
        pretrained_folder("k", tmp_path / "noconfig")
    (tmp_path / "film.pt").write_bytes(b"x")
    with pytest.raises(InputError, match=r"k=.*film.pt.*only .safetensors"):
        weights_file("k", tmp_path / "film.pt")
