"""Security basics, checked on the source itself: no unpickling, no shell strings, no code run from data, params
paths stay in the repository. The scan and its rules: tests/unsafe_code.py; each rule has a snippet it must find
(``DODGES``) and a safe twin it must accept (``SAFE``).
"""

import pytest

from kw.config import structured
from kw.errors import InputError
from kw.gaps.config import GapModelConfig
from kw.generator.config import GeneratorConfig, TrainGeneratorConfig, VaeConfig
from kw.interp.config import FilmConfig
from kw.weights import check_param_path, load_pretrained, pretrained_folder, weights_file
from unsafe_code import ROOT, SCANNED, SOURCES, findings


def test_sources_are_scanned():
    assert len(SOURCES) > 30 and any(p.name == "rollout.py" for p in SOURCES)
    assert {p.relative_to(ROOT).parts[0] for p in SOURCES} == set(SCANNED)


def test_no_unpickling_shell_strings_or_eval_in_the_project():
    assert [f for p in SOURCES for f in findings(p)] == []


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
    (
        "from transformers import AutoModel\nAutoModel.from_pretrained(folder)\n",
        "2: from_pretrained without use_safetensors=True",
    ),
    (
        "from diffusers import CogVideoXTransformer3DModel as T\nT.from_pretrained(f, use_safetensors=False)\n",
        "2: from_pretrained without use_safetensors=True",
    ),
    ("cls.from_pretrained(folder, **kwargs)\n", "1: from_pretrained without use_safetensors=True"),
    ("getattr(model_class, 'from_pretrained')(folder)\n", "1: from_pretrained without use_safetensors=True"),
    (
        "from transformers import AutoModel as MyTokenizer\nMyTokenizer.from_pretrained(folder)\n",
        "2: from_pretrained without use_safetensors=True",
    ),
    ("transformer.load_lora_adapter(folder, prefix=None)\n", "1: load_lora_adapter without use_safetensors=True"),
    # archives: members with absolute paths or .. land anywhere without tarfile's data filter
    ("import tarfile\ntarfile.open(f).extractall(d)\n", '2: .extractall without filter="data"'),
    ("import zipfile\nwith zipfile.ZipFile(f) as z:\n    z.extractall(d)\n", '3: .extractall without filter="data"'),
    ("import tarfile\ntarfile.open(f).extract(m, d, filter='tar')\n", '2: .extract without filter="data"'),
    ("import shutil\nshutil.unpack_archive(f, d)\n", '2: shutil.unpack_archive without filter="data"'),
    ("from shutil import unpack_archive as u\nu(f, d, filter=None)\n", "2: shutil.unpack_archive without"),
    # XML: entity expansion
    ("import xml.etree.ElementTree as ET\nET.parse(path)\n", "2: xml.etree.ElementTree.parse parses XML"),
    ("from xml.dom import minidom\nminidom.parseString(text)\n", "2: xml.dom.minidom.parseString parses XML"),
    ("from lxml import etree\netree.fromstring(text)\n", "2: lxml.etree.fromstring parses XML"),
    ("import xml.sax\nxml.sax.parse(path, handler)\n", "2: xml.sax.parse parses XML"),
    # numpy's allow_pickle by position: load(file, mmap_mode, allow_pickle)
    ("import numpy as np\nnp.load('a.npy', None, True)\n", "2: numpy.load with allow_pickle"),
    ("import numpy as np\nnp.load(*args)\n", "2: numpy.load *args hide"),
    # code from a hub repository
    (
        "from transformers import AutoModel\n"
        "AutoModel.from_pretrained(f, use_safetensors=True, trust_remote_code=True)\n",
        "2: trust_remote_code runs the repository's code",
    ),
    (
        "from transformers import AutoTokenizer\nAutoTokenizer.from_pretrained(f, trust_remote_code=flag)\n",
        "2: trust_remote_code runs",
    ),
    # programs outside subprocess's list form
    ("import os\nos.execl('/bin/sh', 'sh', '-c', cmd)\n", "2: os.execl replaces the process"),
    ("from os import execvp\nexecvp('sh', ['sh', '-c', cmd])\n", "2: os.execvp replaces the process"),
    ("import os\nos.spawnlp(os.P_WAIT, 'sh', 'sh', '-c', cmd)\n", "2: os.spawnlp starts a program"),
    ("import os\nos.posix_spawn('/bin/sh', ['sh', '-c', cmd], os.environ)\n", "2: os.posix_spawn starts"),
    ("import pty\npty.spawn(['sh', '-c', cmd])\n", "2: pty.spawn runs a program"),
    ("import subprocess\nsubprocess.run(*command)\n", "2: subprocess.run *args hide"),
    # code run from text
    ("compile(text, 'x', 'exec')\n", "1: builtins.compile compiles code"),
    ("import code\ncode.InteractiveInterpreter().runsource(text)\n", "2: code.InteractiveInterpreter runs source"),
    ("from code import InteractiveConsole as C\nC().push(line)\n", "2: code.InteractiveConsole runs source"),
    ("import runpy\nrunpy.run_path(path)\n", "2: runpy.run_path runs a file's code"),
    # torch's own unpicklers
    ("import torch\ntorch.package.PackageImporter(f).load_pickle('m', 'x.pkl')\n", "2: torch.package.PackageImporter"),
    ("from torch.package import PackageImporter\n", "1: imports from torch.package"),
    ("import torch\nimporter = torch.package.PackageImporter\n", "2: reaches torch.package"),
    ("from accelerate.utils import load\nload(path, weights_only=False)\n", "2: accelerate.utils.load without"),
    ("import accelerate\naccelerate.utils.load(path)\n", "2: accelerate.utils.load without weights_only=True"),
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
    "import tarfile\ntarfile.open(f).extractall(d, filter='data')\n",
    "import shutil\nshutil.unpack_archive(f, d, filter='data')\nshutil.make_archive(base, 'gztar', d)\n",
    "import json\njson.loads(text)\n",  # JSON, not XML: no entities
    "import numpy as np\nnp.load('a.npy', None, False)\nnp.load('b.npy', 'r')\n",
    "from transformers import AutoModel\nAutoModel.from_pretrained(f, use_safetensors=True, trust_remote_code=False)\n",
    "import os\nos.environ.get('HOME')\nos.path.exists(p)\nos.replace(a, b)\nos.execute = None\n",
    "import re\nimport torch\nre.compile('a+')\ntorch.compile(model)\n",
    "import pty\nmaster, slave = pty.openpty()\n",
    "from accelerate.utils import load\nload(path, weights_only=True)\n",
    "import subprocess\nsubprocess.run([*command, '--quiet'], check=True)\n",
]


@pytest.mark.parametrize("source, finding", DODGES, ids=[d[1] for d in DODGES])
def test_the_scan_catches_each_pattern(tmp_path, source, finding):
    path = tmp_path / "bad.py"
    path.write_text(source)
    found = findings(path, tmp_path)
    assert any(f.startswith(f"bad.py:{finding}") for f in found), found


@pytest.mark.parametrize("source", SAFE)
def test_the_scan_accepts_safe_forms(tmp_path, source):
    path = tmp_path / "ok.py"
    path.write_text(source)
    assert findings(path, tmp_path) == []


@pytest.mark.parametrize(
    "value, ok",
    [
        ("", True),
        ("weights/CogVideoX1.5-5B-I2V", True),
        ("data/film.safetensors", True),
        ("/opt/ckpt/resnet-50", True),
        ("weights/../weights/x", True),
        ("../weights", False),
        ("weights/../../etc", False),
        ("models/x", False),
        ("src/kw", False),
        (".", False),
        ("~/.ssh", False),
    ],
)
def test_relative_param_paths_stay_in_the_repositorys_data_folders(value, ok):
    if ok:
        assert check_param_path("k", value) == value
    else:
        with pytest.raises(InputError, match=r"k=.*relative path must stay inside"):
            check_param_path("k", value)


@pytest.mark.parametrize(
    "cls, key",
    [(GapModelConfig, "weights"), (FilmConfig, "weights"), (VaeConfig, "pretrained"), (GeneratorConfig, "pretrained")],
)
def test_every_weights_param_is_path_checked(cls, key):
    with pytest.raises(InputError, match=f"model.{key}='../outside'"):
        cls(**{key: "../outside"})


@pytest.mark.parametrize(
    "cls, key, wrong",
    [
        (GapModelConfig, "weights", "file"),
        (FilmConfig, "weights", "folder"),
        (VaeConfig, "pretrained", "file"),
        (GeneratorConfig, "pretrained", "file"),
    ],
)
def test_a_weights_param_naming_the_wrong_kind_of_path_is_refused(cls, key, wrong, tmp_path):
    """``train_gap.model.weights=/etc/passwd``: a file where a weights folder belongs (or the reverse) is refused
    when the params are checked, not when the stage opens it; a path that does not exist yet is left to the stage."""
    (tmp_path / "file").write_text("root:x:0:0")
    (tmp_path / "folder").mkdir()
    with pytest.raises(InputError, match=f"model.{key}='{tmp_path / wrong}': is a {wrong}, not a"):
        cls(**{key: str(tmp_path / wrong)})
    assert getattr(cls(**{key: str(tmp_path / "not_there")}), key) == str(tmp_path / "not_there")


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
