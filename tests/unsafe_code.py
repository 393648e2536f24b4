"""The unsafe-code scan behind tests/test_security.py: the syntax tree of every project Python file, with what each
name stands for resolved (``import torch as th``, ``from torch import serialization``, ``from subprocess import run
as r``, ``getattr(torch, "load")``, ``importlib.import_module("torch")``, ``t = torch``).

Findings, each ``file:line: what``:
- unpickling (``pickle`` and its kin imported or reached, ``torch.load`` without ``weights_only=True``, ``np.load``
  with ``allow_pickle`` by keyword or position, ``torch.jit.load``, ``torch.package``, ``pandas.read_pickle``);
- building objects or running code (unsafe YAML loaders, ``eval`` / ``exec`` / ``compile``, ``code``'s interpreters,
  ``runpy``, ``trust_remote_code`` not ``False``);
- shells and programs outside ``subprocess``'s list form (``shell=``, a string command, ``os.system`` / ``popen`` /
  ``exec*`` / ``spawn*`` / ``posix_spawn*``, ``pty.spawn``);
- archive extraction without ``filter="data"`` (``extract`` / ``extractall``, ``shutil.unpack_archive``) and XML
  parsing with the standard library's parsers (entity expansion; ``defusedxml`` is the safe kind);
- weights: every ``from_pretrained`` / ``load_lora_adapter`` / ``load_lora_weights`` passes ``use_safetensors=True``,
  except on a class whose name ends in ``Tokenizer``, ``TokenizerFast`` or ``Scheduler`` (they read JSON and text).
A watched function that is not called where it is named (``f = torch.load``) is a finding too: its arguments could
not be checked. A name computed at run time (``getattr(torch, name)``) cannot be read here:
tests/test_loads_without_pickle.py loads every model folder the pipeline writes with the pickle loaders patched to
raise.
"""

import ast
import builtins
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ("src", "stages", "benchmarks", "hydra_plugins")
SOURCES = sorted(p for d in SCANNED for p in (ROOT / d).rglob("*.py"))
UNSAFE_MODULES = {"pickle", "_pickle", "cPickle", "cloudpickle", "dill", "joblib", "marshal", "shelve"}
WATCHED_MODULES = UNSAFE_MODULES | {
    "torch",
    "numpy",
    "pandas",
    "yaml",
    "subprocess",
    "os",
    "importlib",
    "builtins",
    "accelerate",
    "shutil",
    "tarfile",
    "zipfile",
    "pty",
    "code",
    "runpy",
    "xml",
    "lxml",
}
EXEC_FAMILY = [f"os.{n}" for n in ("execl", "execle", "execlp", "execlpe", "execv", "execve", "execvp", "execvpe")]
SPAWN_FAMILY = [
    f"os.{n}"
    for n in (
        "spawnl",
        "spawnle",
        "spawnlp",
        "spawnlpe",
        "spawnv",
        "spawnve",
        "spawnvp",
        "spawnvpe",
        "posix_spawn",
        "posix_spawnp",
    )
]
XML_PARSERS = (
    [
        f"{m}.{f}"
        for m in ("xml.etree.ElementTree", "xml.etree.cElementTree", "lxml.etree")
        for f in ("parse", "iterparse", "fromstring", "XML", "XMLParser", "fromstringlist", "XMLPullParser")
    ]
    + [f"xml.dom.{m}.{f}" for m in ("minidom", "pulldom") for f in ("parse", "parseString")]
    + ["xml.sax.parse", "xml.sax.parseString", "xml.sax.make_parser", "xml.dom.expatbuilder.parse"]
)
ALWAYS = {  # unpickle, run a shell or run code whatever the arguments
    "torch.jit.load": "unpickles (a TorchScript archive)",
    "torch.hub.load": "runs a hub repository's code",
    "torch.hub.load_state_dict_from_url": "downloads and unpickles",
    "pandas.read_pickle": "unpickles",
    "pandas.io.pickle.read_pickle": "unpickles",
    "yaml.unsafe_load": "builds any object (use yaml.safe_load)",
    "yaml.unsafe_load_all": "builds any object (use yaml.safe_load_all)",
    "yaml.full_load": "builds arbitrary objects (use yaml.safe_load)",
    "yaml.full_load_all": "builds arbitrary objects (use yaml.safe_load_all)",
    "os.system": "runs a shell string",
    "os.popen": "runs a shell string",
    "subprocess.getoutput": "runs a shell string",
    "subprocess.getstatusoutput": "runs a shell string",
    "asyncio.create_subprocess_shell": "runs a shell string",
    "builtins.eval": "runs code",
    "builtins.exec": "runs code",
    "builtins.compile": "compiles code to run",
    "code.InteractiveInterpreter": "runs source it is given",
    "code.InteractiveConsole": "runs source it is given",
    "code.interact": "runs source it is given",
    "code.compile_command": "compiles code to run",
    "runpy.run_path": "runs a file's code",
    "runpy.run_module": "runs a module's code",
    "pty.spawn": "runs a program outside subprocess's checks",
    "torch.package.PackageImporter": "unpickles (torch.package)",
    **{name: "replaces the process with a program (use subprocess with a list)" for name in EXEC_FAMILY},
    **{name: "starts a program outside subprocess's checks" for name in SPAWN_FAMILY},
    **{name: "parses XML with entity expansion (use defusedxml)" for name in XML_PARSERS},
}
UNSAFE_PREFIXES = {"torch.package": "unpickles (torch.package)"}  # anything under these names
EXTRACTORS = {"extract", "extractall"}  # tarfile / zipfile members: need filter="data" (tarfile's member filter)
TORCH_LOADS = {
    "torch.load",
    "torch.serialization.load",  # safe with weights_only=True
    "accelerate.utils.load",
    "accelerate.utils.other.load",
}
YAML_LOADS = {"yaml.load", "yaml.load_all"}  # safe with a safe Loader
SAFE_YAML_LOADERS = {"yaml.SafeLoader", "yaml.CSafeLoader", "yaml.BaseLoader", "yaml.CBaseLoader"}
SUBPROCESS_CALLS = {f"subprocess.{n}" for n in ("run", "Popen", "call", "check_call", "check_output")}
IMPORTERS = {"importlib.import_module", "builtins.__import__", "importlib.__import__"}
UNPACKERS = {"shutil.unpack_archive"}  # need filter="data"
WATCHED = set(ALWAYS) | TORCH_LOADS | YAML_LOADS | SUBPROCESS_CALLS | IMPORTERS | UNPACKERS | {"numpy.load"}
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
                self.names.update(
                    {a.asname or a.name.split(".")[0]: a.name if a.asname else a.name.split(".")[0] for a in node.names}
                )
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
    if (
        isinstance(func, ast.Call)
        and getattr(func.func, "id", "") == "getattr"
        and len(func.args) >= 2
        and _string(func.args[1])
    ):
        return func.args[0], _string(func.args[1])
    return None, None


def _call_problem(name: str, node: ast.Call, resolve: _Names):
    """Why the call ``node`` of the watched function ``name`` is unsafe, or None."""
    keywords = {k.arg: k.value for k in node.keywords}
    if name in ALWAYS:
        return ALWAYS[name]
    if None in keywords:
        return "**kwargs hide the arguments the scan must check"
    if any(isinstance(a, ast.Starred) for a in node.args):
        return "*args hide the arguments the scan must check"
    if name in TORCH_LOADS and not _const(keywords.get("weights_only"), True):
        return "without weights_only=True"
    if name == "numpy.load":  # load(file, mmap_mode=None, allow_pickle=False, ...)
        flag = keywords.get("allow_pickle", node.args[2] if len(node.args) > 2 else None)
        if flag is not None and not _const(flag, False):
            return "with allow_pickle"
    if name in UNPACKERS and _string(keywords.get("filter")) != "data":
        return 'without filter="data" (members could land outside the folder)'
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


def findings(path: Path, root: Path = ROOT) -> list:
    """Every unsafe form in ``path``, as ``file:line: what`` (the rules: this module's docstring)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    where = lambda node: f"{path.relative_to(root)}:{node.lineno}"  # noqa: E731
    resolve, found, called = _Names(tree), [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [f"{where(node)}: imports {a.name}" for a in node.names if a.name.split(".")[0] in UNSAFE_MODULES]
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            top = node.module.split(".")[0]
            if top in UNSAFE_MODULES or any(
                node.module == p or node.module.startswith(p + ".") for p in UNSAFE_PREFIXES
            ):
                found.append(f"{where(node)}: imports from {node.module}")
            elif top in WATCHED_MODULES and any(a.name == "*" for a in node.names):
                found.append(f"{where(node)}: from {node.module} import * (names the scan cannot resolve)")
        if not isinstance(node, ast.Call):
            continue
        called.add(id(node.func))
        name = resolve(node.func)
        keywords = {k.arg: k.value for k in node.keywords}
        if "trust_remote_code" in keywords and not _const(keywords["trust_remote_code"], False):
            found.append(f"{where(node)}: trust_remote_code runs the repository's code")
        prefix = next((p for p in UNSAFE_PREFIXES if name and (name == p or name.startswith(p + "."))), None)
        if prefix:
            found.append(f"{where(node)}: {name} {UNSAFE_PREFIXES[prefix]}")
        problem = _call_problem(name, node, resolve) if name in WATCHED else None
        if problem:
            found.append(f"{where(node)}: {name} {problem}")
        receiver, method = _method(node.func)
        if method in EXTRACTORS and name not in WATCHED and _string(keywords.get("filter")) != "data":
            found.append(f'{where(node)}: .{method} without filter="data" (members could land outside the folder)')
        if method in WEIGHT_LOADERS:
            owner = resolve(receiver) or getattr(receiver, "id", getattr(receiver, "attr", ""))
            keywords = {k.arg: k.value for k in node.keywords}
            if not owner.split(".")[-1].endswith(NO_WEIGHTS) and not _const(keywords.get("use_safetensors"), True):
                found.append(f"{where(node)}: {method} without use_safetensors=True")
    for node in ast.walk(tree):  # named but not called (``f = torch.load``), or reaching an unsafe module
        if (
            not isinstance(node, (ast.Name, ast.Attribute, ast.Subscript, ast.Call))
            or id(node) in called
            or not isinstance(getattr(node, "ctx", ast.Load()), ast.Load)
        ):
            continue
        name = resolve(node) or ""
        if name in WATCHED:
            found.append(f"{where(node)}: {name} named without a call the scan can check")
        found += [f"{where(node)}: reaches {part}" for part in name.split(".") if part in UNSAFE_MODULES]
        found += [f"{where(node)}: reaches {p}" for p in UNSAFE_PREFIXES if name == p or name.startswith(p + ".")]
    return sorted(set(found))
