"""Security basics, checked on the source itself: no unpickling, no shell strings, params paths stay in the repo.

The scan walks the syntax tree of every project Python file (``src``, ``stages``, ``benchmarks``, ``hydra_plugins``)
and resolves what each name stands for (``import torch as th``, ``from torch import serialization``, ``from subprocess
import run as r``, ``getattr(torch, "load")``, ``importlib.import_module("torch")``, ``t = torch``), so a new
``th.serialization.load(path)`` or ``sp.run(cmd, shell=True)`` fails here with its file and line. A watched function
that is not called where it is named (``f = torch.load``) is a finding too: its arguments could not be checked.
Weights rule: every ``from_pretrained`` / ``load_lora_adapter`` / ``load_lora_weights`` passes ``use_safetensors=True``,
except on a class whose name ends in ``Tokenizer``, ``TokenizerFast`` or ``Scheduler`` (they read JSON and text only).
A name computed at run time (``getattr(torch, name)``) cannot be read here: tests/test_loads_without_pickle.py loads
every model folder the pipeline writes with the pickle loaders patched to raise.
"""

import ast
import builtins
from pathlib import Path

import pytest

from kw.config import structured
from kw.errors import InputError
from kw.gaps.config import GapModelConfig
from kw.generator.config import GeneratorConfig, TrainGeneratorConfig, VaeConfig
from kw.interp.config import FilmConfig
from kw.weights import check_param_path, load_pretrained, pretrained_folder, weights_file

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("src", "stages", "benchmarks", "hydra_plugins")
SOURCES = sorted(p for d in SCANNED for p in (ROOT / d).rglob("*.py"))
UNSAFE_MODULES = {"pickle", "_pickle", "cPickle", "cloudpickle", "dill", "joblib", "marshal", "shelve"}
WATCHED_MODULES = UNSAFE_MODULES | {"torch", "numpy", "pandas", "yaml", "subprocess", "os", "importlib", "builtins"}
ALWAYS = {  # unpickle, run a shell or run code whatever the arguments
    "torch.jit.load": "unpickles (a TorchScript archive)", "torch.hub.load": "runs a hub repository's code",
    "torch.hub.load_state_dict_from_url": "downloads and unpickles", "pandas.read_pickle": "unpickles",
    "pandas.io.pickle.read_pickle": "unpickles", "yaml.unsafe_load": "builds any object (use yaml.safe_load)",
    "yaml.unsafe_load_all": "builds any object (use yaml.safe_load_all)",
    "yaml.full_load": "builds arbitrary objects (use yaml.safe_load)",
    "yaml.full_load_all": "builds arbitrary objects (use yaml.safe_load_all)",
    "os.system": "runs a shell string", "os.popen": "runs a shell string",
    "subprocess.getoutput": "runs a shell string", "subprocess.getstatusoutput": "runs a shell string",
    "asyncio.create_subprocess_shell": "runs a shell string", "builtins.eval": "runs code",
    "builtins.exec": "runs code",
}
TORCH_LOADS = {"torch.load", "torch.serialization.load"}  # safe with weights_only=True
YAML_LOADS = {"yaml.load", "yaml.load_all"}  # safe with a safe Loader
SAFE_YAML_LOADERS = {"yaml.SafeLoader", "yaml.CSafeLoader", "yaml.BaseLoader", "yaml.CBaseLoader"}
SUBPROCESS_CALLS = {f"subprocess.{n}" for n in ("run", "Popen", "call", "check_call", "check_output")}
IMPORTERS = {"importlib.import_module", "builtins.__import__", "importlib.__import__"}
WATCHED = set(ALWAYS) | TORCH_LOADS | YAML_LOADS | SUBPROCESS_CALLS | IMPORTERS | {"numpy.load"}
WEIGHT_LOADERS = {"from_pretrained", "load_lora_adapter", "load_lora_weights"}  # need use_safetensors=True
NO_WEIGHTS = ("Tokenizer", "TokenizerFast", "Scheduler")  # receivers that read JSON / text, never weights
BUILTINS = set(dir(builtins))


def _const(node, value) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def _string(node):
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


class _Names:
    """The dotted name an expression stands for (``th.serialization.load`` -> ``torch.serialization.load``)."""

    def __init__(self, tree: ast.AST):
        self.names = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):  # ``import a.b`` binds ``a``; ``import a.b as c`` binds ``c`` to a.b
                self.names.update({a.asname or a.name.split(".")[0]: a.name if a.asname else a.name.split(".")[0]
                                   for a in node.names})
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                self.names.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names if a.name != "*"})
        for _ in range(3):  # plain rebinding, ``t = torch`` (a module or function under another name)
            for node in ast.walk(tree):
                if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                    target, value = node.targets[0].id, self(node.value)
                    if value and target not in self.names:
                        self.names[target] = value

    def __call__(self, node):
        if isinstance(node, ast.Name):
            return self.names.get(node.id) or (f"builtins.{node.id}" if node.id in BUILTINS else None)
        if isinstance(node, ast.Attribute):
            base = self(node.value)
            return f"{base}.{node.attr}" if base else None
        if isinstance(node, ast.Subscript) and self(node.value) == "sys.modules":
            return _string(node.slice)
        if isinstance(node, ast.Call) and node.args:
            func, first = self(node.func), _string(node.args[0])
            if func == "builtins.getattr" and len(node.args) >= 2 and _string(node.args[1]):
                base = self(node.args[0])
                return f"{base}.{_string(node.args[1])}" if base else None
            if func == "importlib.import_module" and first:
                return first
            if func in ("builtins.__import__", "importlib.__import__") and first:
                return first.split(".")[0]
        return None


def _method(func):
    """``(receiver, name)`` of ``x.name`` or ``getattr(x, "name")``, else ``(None, None)``."""
    if isinstance(func, ast.Attribute):
        return func.value, func.attr
    if isinstance(func, ast.Call) and getattr(func.func, "id", "") == "getattr" and len(func.args) >= 2 \
            and _string(func.args[1]):
        return func.args[0], _string(func.args[1])
    return None, None


def _call_problem(name: str, node: ast.Call, resolve: _Names):
    """Why the call ``node`` of the watched function ``name`` is unsafe, or None."""
    keywords = {k.arg: k.value for k in node.keywords}
    if name in ALWAYS:
        return ALWAYS[name]
    if None in keywords:
        return "**kwargs hide the arguments the scan must check"
    if name in TORCH_LOADS and not _const(keywords.get("weights_only"), True):
        return "without weights_only=True"
    if name == "numpy.load" and "allow_pickle" in keywords and not _const(keywords["allow_pickle"], False):
        return "with allow_pickle"
    if name in YAML_LOADS:
        loader = keywords.get("Loader", node.args[1] if len(node.args) > 1 else None)
        if resolve(loader) not in SAFE_YAML_LOADERS:
            return "without Loader=yaml.SafeLoader (use yaml.safe_load)"
    if name in SUBPROCESS_CALLS:
        if "shell" in keywords and not _const(keywords["shell"], False):
            return "with shell="
        if node.args and not isinstance(node.args[0], (ast.List, ast.Name, ast.Tuple)):
            return "with a non-list command"
    if name in IMPORTERS:
        module = _string(node.args[0]) if node.args else None
        if module is None:
            return "a module named at run time"
        if module.split(".")[0] in UNSAFE_MODULES:
            return f"imports {module}"
    return None


def _findings(path: Path, root: Path = ROOT) -> list:
    """Every unsafe form in ``path``, as ``file:line: what`` (the rules: this module's docstring)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    where = lambda node: f"{path.relative_to(root)}:{node.lineno}"  # noqa: E731
    resolve, found, called = _Names(tree), [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [f"{where(node)}: imports {a.name}" for a in node.names if a.name.split(".")[0] in UNSAFE_MODULES]
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            top = node.module.split(".")[0]
            if top in UNSAFE_MODULES:
                found.append(f"{where(node)}: imports from {node.module}")
            elif top in WATCHED_MODULES and any(a.name == "*" for a in node.names):
                found.append(f"{where(node)}: from {node.module} import * (names the scan cannot resolve)")
        if not isinstance(node, ast.Call):
            continue
        called.add(id(node.func))
        name = resolve(node.func)
        problem = _call_problem(name, node, resolve) if name in WATCHED else None
        if problem:
            found.append(f"{where(node)}: {name} {problem}")
        receiver, method = _method(node.func)
        if method in WEIGHT_LOADERS:
            owner = resolve(receiver) or getattr(receiver, "id", getattr(receiver, "attr", ""))
            keywords = {k.arg: k.value for k in node.keywords}
            if not owner.split(".")[-1].endswith(NO_WEIGHTS) and not _const(keywords.get("use_safetensors"), True):
                found.append(f"{where(node)}: {method} without use_safetensors=True")
    for node in ast.walk(tree):  # named but not called (``f = torch.load``), or reaching an unsafe module
        if not isinstance(node, (ast.Name, ast.Attribute, ast.Subscript, ast.Call)) or id(node) in called \
                or not isinstance(getattr(node, "ctx", ast.Load()), ast.Load):
            continue
        name = resolve(node) or ""
        if name in WATCHED:
            found.append(f"{where(node)}: {name} named without a call the scan can check")
        found += [f"{where(node)}: reaches {part}" for part in name.split(".") if part in UNSAFE_MODULES]
    return sorted(set(found))


def test_sources_are_scanned():
    assert len(SOURCES) > 30 and any(p.name == "rollout.py" for p in SOURCES)
    assert {p.relative_to(ROOT).parts[0] for p in SOURCES} == set(SCANNED)


def test_no_unpickling_shell_strings_or_eval_in_the_project():
    findings = [f for p in SOURCES for f in _findings(p)]
    assert findings == []


DODGES = [  # (source, the finding it must give)
    ("import pickle\n", "1: imports pickle"),
    ("from dill import loads\n", "1: imports from dill"),
    ("from torch import load as read\nread('x.pt')\n", "2: torch.load without weights_only=True"),
    ("from torch import load\nstates = map(load, paths)\n", "2: torch.load named without a call"),
    ("import torch as th\nth.load('x.pt')\n", "2: torch.load without weights_only=True"),
    ("import torch\ntorch.load('x.pt', weights_only=False)\n", "2: torch.load without weights_only=True"),
    ("import torch\ntorch.load('x.pt', **options)\n", "2: torch.load **kwargs hide"),
    ("import torch\ngetattr(torch, 'load')('x.pt')\n", "2: torch.load without weights_only=True"),
    ("import torch\nread = getattr(torch, 'load')\n", "2: torch.load named without a call"),
    ("import torch\nt = torch\nt.load('x.pt')\n", "3: torch.load without weights_only=True"),
    ("import torch\ntorch.jit.load('m.pt')\n", "2: torch.jit.load unpickles"),
    ("import torch.jit as tj\ntj.load('m.pt')\n", "2: torch.jit.load"),
    ("import torch\ntorch.serialization.load('x.pt')\n", "2: torch.serialization.load without weights_only"),
    ("from torch import serialization\nserialization.load('x.pt')\n", "2: torch.serialization.load without"),
    ("import importlib\nimportlib.import_module('torch').load('x.pt')\n", "2: torch.load without"),
    ("import torch\ntorch.hub.load('repo', 'model')\n", "2: torch.hub.load"),
    ("import numpy as np\nnp.load('a.npy', allow_pickle=True)\n", "2: numpy.load with allow_pickle"),
    ("from numpy import load\nload('a.npy', allow_pickle=flag)\n", "2: numpy.load with allow_pickle"),
    ("import pandas as pd\npd.read_pickle('t.pkl')\n", "2: pandas.read_pickle unpickles"),
    ("import yaml\nyaml.unsafe_load(text)\n", "2: yaml.unsafe_load builds any object"),
    ("import yaml\nyaml.full_load(text)\n", "2: yaml.full_load builds arbitrary objects"),
    ("from yaml import full_load_all as read\nread(text)\n", "2: yaml.full_load_all"),
    ("import yaml\nyaml.load(text)\n", "2: yaml.load without Loader=yaml.SafeLoader"),
    ("import yaml\nyaml.load(text, Loader=yaml.FullLoader)\n", "2: yaml.load without Loader=yaml.SafeLoader"),
    ("import yaml\nyaml.load(text, yaml.UnsafeLoader)\n", "2: yaml.load without Loader=yaml.SafeLoader"),
    ("import subprocess\nsubprocess.run('dvc repro ' + name, shell=True)\n", "2: subprocess.run with shell="),
    ("import subprocess as sp\nsp.run(['ls'], shell=True)\n", "2: subprocess.run with shell="),
    ("from subprocess import run as r\nr(cmd, shell=1)\n", "2: subprocess.run with shell="),
    ("from subprocess import Popen\nPopen(f'dvc exp run -S {p}')\n", "2: subprocess.Popen with a non-list"),
    ("import subprocess\nsubprocess.getoutput('ls ' + d)\n", "2: subprocess.getoutput runs a shell string"),
    ("from os import system\nsystem('rm -rf ' + d)\n", "2: os.system runs a shell string"),
    ("import importlib\nimportlib.import_module('pickle')\n", "2: importlib.import_module imports pickle"),
    ("from importlib import import_module as im\nim('pickle').loads(b)\n", "2: reaches pickle"),
    ("__import__('pickle')\n", "1: builtins.__import__ imports pickle"),
    ("import importlib\nimportlib.import_module(name)\n", "2: importlib.import_module a module named at run"),
    ("import sys\nsys.modules['pickle'].loads(b)\n", "2: reaches pickle"),
    ("import torch\ntorch.serialization.pickle.loads(b)\n", "2: reaches pickle"),
    ("eval(text)\n", "1: builtins.eval runs code"),
    ("from torch import *\n", "1: from torch import *"),
    ("from transformers import AutoModel\nAutoModel.from_pretrained(folder)\n",
     "2: from_pretrained without use_safetensors=True"),
    ("from diffusers import CogVideoXTransformer3DModel as T\nT.from_pretrained(f, use_safetensors=False)\n",
     "2: from_pretrained without use_safetensors=True"),
    ("cls.from_pretrained(folder, **kwargs)\n", "1: from_pretrained without use_safetensors=True"),
    ("getattr(model_class, 'from_pretrained')(folder)\n", "1: from_pretrained without use_safetensors=True"),
    ("from transformers import AutoModel as MyTokenizer\nMyTokenizer.from_pretrained(folder)\n",
     "2: from_pretrained without use_safetensors=True"),
    ("transformer.load_lora_adapter(folder, prefix=None)\n", "1: load_lora_adapter without use_safetensors=True"),
]
SAFE = [
    "import torch as th\nth.load('x.pt', weights_only=True)\nfrom torch import nn\n",
    "from torch import serialization\nserialization.load('x.pt', weights_only=True)\n",
    "import numpy as np\nnp.load('a.npz')\nnp.load('b.npy', allow_pickle=False, mmap_mode='r')\n",
    "import yaml\nyaml.safe_load(text)\nyaml.load(text, Loader=yaml.SafeLoader)\nyaml.safe_dump(data)\n",
    "from yaml import CSafeLoader, load\nload(text, CSafeLoader)\n",
    "import subprocess as sp\nsp.run(['dvc', 'repro'], check=True)\nsp.run(args, shell=False)\n",
    "from subprocess import run\nrun(['git', 'status'], capture_output=True)\n",
    "import importlib\nimportlib.import_module('kw.data')\nimportlib.util.find_spec('torchvision')\n",
    "import torch\ntorch.zeros(2).to(getattr(torch, dtype_name))\nmodel.eval()\n",
    "from transformers import AutoModel, AutoTokenizer\nAutoModel.from_pretrained(f, use_safetensors=True)\n"
    "AutoTokenizer.from_pretrained(f, local_files_only=True)\n",
    "from diffusers import CogVideoXDPMScheduler\nCogVideoXDPMScheduler.from_pretrained(f, local_files_only=True)\n",
    "transformer.load_lora_adapter(folder, prefix=None, use_safetensors=True)\nmodel.save_pretrained(folder)\n",
]


@pytest.mark.parametrize("source, finding", DODGES, ids=[d[1] for d in DODGES])
def test_the_scan_catches_each_pattern(tmp_path, source, finding):
    path = tmp_path / "bad.py"
    path.write_text(source)
    found = _findings(path, tmp_path)
    assert any(f.startswith(f"bad.py:{finding}") for f in found), found


@pytest.mark.parametrize("source", SAFE)
def test_the_scan_accepts_safe_forms(tmp_path, source):
    path = tmp_path / "ok.py"
    path.write_text(source)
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
