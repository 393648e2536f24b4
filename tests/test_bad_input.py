"""Bad input, systematically: one table of broken data files and bad params, each run through a stage's entry
point (``kw.errors.run_stage``, what ``python stages/<name>.py`` runs).

Every case must end the stage with exit status 2 and exactly one error line, ``<stage>: error: ...``, naming the
offending file / demo / key or param and its value; no traceback, and no output left behind. Cases that are
*not* errors (instructions with odd characters) must give the right result instead. ``CASES`` is the table.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, Optional, Tuple

import h5py
import numpy as np
import pytest
import yaml

from kw.data.prepared_split import PreparedDataset
from kw.errors import run_stage
from kw.tools.params import compose_params
from conftest import corrupt_global_heap
from libero_writer import marked_demo, write_libero

REPO = Path(__file__).resolve().parents[1]
TASK = "raw/libero_90/T_demo.hdf5"
ARGV = {  # each stage's positional arguments, relative to the case's folder
    "simulate": ["raw", "sheets", "m.json"],
    "prepare": ["raw", "prepared", "m.json"],
    "keyframes": ["prepared", "keyframes", "kreports", "m.json"],
    "train_vae": ["prepared", "vae", "ck", "live"],
    "train_gap": ["prepared", "keyframes", "gap", "ck", "live"],
    "train_interp": ["prepared", "keyframes", "interp", "ck", "live"],
    "train_generator": ["prepared", "keyframes", "vae", "gen", "ck", "live", "raw"],
    "rollout": ["prepared", "keyframes", "vae", "gen", "gap", "interp", "rollout"],
    "evaluate": ["raw", "prepared", "keyframes", "rollout", "m.json", "t.json", "c.json", "ereports"],
    "report": [
        "m.json",
        "t.json",
        "c.json",
        "prepared",
        "keyframes",
        "rollout",
        "live",
        "kreports",
        "index.html",
        "site",
    ],
}
OUTPUTS = (
    "sheets",
    "prepared",
    "keyframes",
    "kreports",
    "vae",
    "gap",
    "interp",
    "gen",
    "rollout",
    "ereports",
    "m.json",
    "t.json",
    "c.json",
    "live",
    "index.html",
    "site",
)


# ----------------------------------------------------------------------------------------------- raw data
def _demo(**changes) -> Dict[str, np.ndarray]:
    demo = marked_demo(100, size=32)
    for key, value in changes.items():
        key = key.replace("__", "/")
        if value is None:
            demo.pop(key)
        elif callable(value):
            demo[key] = value(demo[key])
        else:
            demo[key] = value
    return demo


def _set(index, value):
    def change(a):
        a = a.astype(np.float64).copy()
        a[index] = value
        return a

    return change


def task_file(**changes) -> Callable[[Path], None]:
    """Raw data: the training task file with one demo changed as given, beside a good held-out file."""

    def build(root: Path) -> None:
        write_libero(root / TASK, {"demo_0": _demo(), "demo_3": _demo(**changes)})

    return build


def with_file(edit: Callable[[Path], None]) -> Callable[[Path], None]:
    """Raw data: a good training task file, then ``edit(path)`` applied to it."""

    def build(root: Path) -> None:
        write_libero(root / TASK, {"demo_0": _demo()})
        edit(root / TASK)

    return build


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])


def _zero_header(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[:64] = bytes(64)
    path.write_bytes(bytes(data))


def _corrupt_compressed_chunk(path: Path) -> None:
    with h5py.File(path, "a") as f:
        frames = f["data/demo_0/obs/agentview_rgb"][()]
        del f["data/demo_0/obs/agentview_rgb"]
        f.create_dataset("data/demo_0/obs/agentview_rgb", data=frames, chunks=(10, 32, 32, 3), compression="gzip")
    with h5py.File(path, "r") as f:
        chunk = f["data/demo_0/obs/agentview_rgb"].id.get_chunk_info(2)
    with open(path, "r+b") as out:
        out.seek(chunk.byte_offset + 4)
        out.write(b"\xff" * 16)


def _h5_edit(fn: Callable[[h5py.File], None]) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        with h5py.File(path, "a") as f:
            fn(f)

    return edit


def _replace(f: h5py.File, key: str, obj) -> None:
    del f[key]
    if isinstance(obj, str) and obj == "group":
        f.create_group(key)
    else:
        f.create_dataset(key, data=obj)


def _link(f: h5py.File, key: str, link) -> None:
    del f[key]
    f[key] = link


# --------------------------------------------------------------------------------------------------- cases
@dataclass
class Case:
    id: str
    stage: str
    expect: Tuple[str, ...]  # substrings of the error line; empty: the stage must succeed
    params: Dict[str, object] = field(default_factory=dict)  # dotted overrides of the smoke params
    raw: Optional[Callable[[Path], None]] = None  # builds <case>/raw (LIBERO files)
    setup: Optional[Callable[[Path], None]] = None  # writes other inputs into <case>
    check: Optional[Callable[[Path], None]] = None  # for successful cases: the result is right

    def __str__(self) -> str:
        return self.id


def _prepared_instruction(expected: str) -> Callable[[Path], None]:
    def check(root: Path) -> None:
        with PreparedDataset(root / "prepared" / "train.h5") as ds:
            assert set(ds.column("instruction")) == {expected}

    return check


def _odd_instruction(text: str, expected: str) -> Case:
    def build(root: Path) -> None:
        write_libero(root / TASK, {"demo_0": _demo()}, instruction=text)

    return Case(
        f"instruction {text!r}",
        "prepare",
        (),
        {"prepare.heldin_demos": 0},
        raw=build,
        check=_prepared_instruction(expected),
    )


def _write(rel: str, content: bytes | str) -> Callable[[Path], None]:
    def setup(root: Path) -> None:
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content if isinstance(content, bytes) else content.encode())

    return setup


T = "libero_90/T_demo.hdf5"
LEROBOT = {
    "data.source": "lerobot",
    "data.lerobot_root": "/",
    "data.raw_root": "/",  # the root comes as argv
    "data.simulate_stages": {},
}


def _as_lerobot(edit: Optional[Callable[[Path], None]] = None) -> Callable[[Path], None]:
    """Raw data: the case's LIBERO suites converted to LeRobot v2.1 datasets (``raw/<suite>/``), then ``edit(raw)``."""

    def setup(root: Path) -> None:
        from lerobot_writer import write_v21_images

        (root / "raw").rename(root / "libero_src")
        for suite in ("libero_90", "libero_10"):
            write_v21_images(root / "libero_src", suite, root / "raw" / suite)
        shutil.rmtree(root / "libero_src")
        if edit:
            edit(root / "raw")

    return setup


def _lerobot_version(raw: Path, version: str) -> None:
    info = raw / "libero_90" / "meta" / "info.json"
    info.write_text(info.read_text().replace('"v2.1"', f'"{version}"'))


CASES = [
    # --- the LIBERO reader, through prepare
    Case("truncated file", "prepare", (T, "not a readable HDF5 file"), raw=with_file(_truncate)),
    Case("corrupted header", "prepare", (T, "not a readable HDF5 file"), raw=with_file(_zero_header)),
    Case(
        "corrupted compressed chunk",
        "prepare",
        (T, "demo_0/obs/agentview_rgb: unreadable data"),
        raw=with_file(_corrupt_compressed_chunk),
    ),
    Case(
        "not HDF5 at all",
        "prepare",
        (T, "not a readable HDF5 file"),
        raw=lambda r: _write(TASK, "demo_0,actions\n1,2\n")(r),
    ),
    Case("empty file", "prepare", (T, "not a readable HDF5 file"), raw=lambda r: _write(TASK, b"")(r)),
    Case(
        "missing data group",
        "prepare",
        (T, "data: missing group"),
        raw=with_file(_h5_edit(lambda f: f.move("data", "other"))),
    ),
    Case(
        "data is a dataset",
        "prepare",
        (T, "data: missing group"),
        raw=with_file(_h5_edit(lambda f: _replace(f, "data", np.zeros(3)))),
    ),
    Case(
        "no demo groups",
        "prepare",
        (T, "data: no demo_<i> groups"),
        raw=with_file(_h5_edit(lambda f: f["data"].move("demo_0", "trajectory_0"))),
    ),
    Case(
        "problem_info not JSON",
        "prepare",
        (T, "data.attrs[problem_info]: not valid JSON"),
        raw=with_file(_h5_edit(lambda f: f["data"].attrs.__setitem__("problem_info", "{oops"))),
    ),
    Case(
        "global heap corrupted so that libhdf5 loops",
        "prepare",
        (T, "reading did not finish within 3 s", "the reader was stopped"),
        params={"prepare.read_timeout_s": 3},
        raw=with_file(corrupt_global_heap),
    ),
    Case(
        "demo is a dangling soft link",
        "prepare",
        (T, "demo_7: a soft link to /nowhere that points nowhere"),
        raw=with_file(_h5_edit(lambda f: f["data"].__setitem__("demo_7", h5py.SoftLink("/nowhere")))),
    ),
    Case(
        "actions is a dangling soft link",
        "prepare",
        (T, "demo_0/actions: a soft link to /gone that points nowhere"),
        raw=with_file(_h5_edit(lambda f: _link(f, "data/demo_0/actions", h5py.SoftLink("/gone")))),
    ),
    Case(
        "image is an external link",
        "prepare",
        (T, "demo_0/obs/agentview_rgb: an external link to frames.h5:/rgb; external links are not followed"),
        raw=with_file(
            _h5_edit(lambda f: _link(f, "data/demo_0/obs/agentview_rgb", h5py.ExternalLink("frames.h5", "/rgb")))
        ),
    ),
    Case(
        "data is an external link",
        "prepare",
        (T, "data: an external link to other.hdf5:/data"),
        raw=with_file(_h5_edit(lambda f: _link(f, "data", h5py.ExternalLink("other.hdf5", "/data")))),
    ),
    Case(
        "demo is a dataset",
        "prepare",
        (T, "demo_0: expected a group"),
        raw=with_file(_h5_edit(lambda f: _replace(f, "data/demo_0", np.zeros(3)))),
    ),
    Case("missing actions", "prepare", (T, "demo_3/actions: missing"), raw=task_file(actions=None)),
    Case(
        "missing obs group",
        "prepare",
        (T, "demo_0/obs/ee_pos: missing"),
        raw=with_file(_h5_edit(lambda f: f.__delitem__("data/demo_0/obs"))),
    ),
    Case("missing image", "prepare", (T, "demo_3/obs/agentview_rgb: missing"), raw=task_file(obs__agentview_rgb=None)),
    Case("missing robot_states", "prepare", (T, "demo_3/robot_states: missing"), raw=task_file(robot_states=None)),
    Case(
        "missing gripper_states",
        "prepare",
        (T, "demo_3/obs/gripper_states: missing"),
        raw=task_file(obs__gripper_states=None),
    ),
    Case(
        "state is a group",
        "prepare",
        (T, "demo_0/obs/ee_pos: expected a dataset, found a group"),
        raw=with_file(_h5_edit(lambda f: _replace(f, "data/demo_0/obs/ee_pos", "group"))),
    ),
    Case(
        "actions 6 wide",
        "prepare",
        (T, "demo_3/actions: shape (100, 6), expected (T, 7)"),
        raw=task_file(actions=np.zeros((100, 6))),
    ),
    Case("actions 1-D", "prepare", (T, "demo_3/actions: shape (100,)"), raw=task_file(actions=np.zeros(100))),
    Case(
        "ee_pos 4 wide",
        "prepare",
        (T, "demo_3/obs/ee_pos: shape (100, 4), expected (T, 3)"),
        raw=task_file(obs__ee_pos=np.zeros((100, 4))),
    ),
    Case(
        "float images",
        "prepare",
        (T, "demo_3/obs/agentview_rgb: dtype float32, expected uint8"),
        raw=task_file(obs__agentview_rgb=lambda a: a.astype(np.float32)),
    ),
    Case(
        "grey images",
        "prepare",
        (T, "demo_3/obs/agentview_rgb: shape (100, 32, 32), expected (T, *, *, 3)"),
        raw=task_file(obs__agentview_rgb=lambda a: a[..., 0]),
    ),
    Case(
        "RGBA images",
        "prepare",
        (T, "demo_3/obs/agentview_rgb: shape (100, 32, 32, 4)"),
        raw=task_file(obs__agentview_rgb=lambda a: np.concatenate([a, a[..., :1]], -1)),
    ),
    Case(
        "string states",
        "prepare",
        (T, "demo_3/obs/joint_states: dtype |S2, expected a real number type"),
        raw=task_file(obs__joint_states=np.full((100, 7), b"ab")),
    ),
    Case(
        "finite but absurd state",
        "prepare",
        (T, "demo_3/obs/ee_pos: value 1e+306 at step 7 is beyond +-1e+06"),
        raw=task_file(obs__ee_pos=_set((7, 1), 1e306)),
    ),
    Case(
        "finite but absurd action",
        "prepare",
        (T, "demo_3/actions: value -3e+200 at step 0 is beyond +-1e+06"),
        raw=task_file(actions=_set((0, 0), -3e200)),
    ),
    Case(
        "images a scalar (the long fuzz)",
        "prepare",
        (T, "demo_3/obs/agentview_rgb: shape (), but actions has 100 steps"),
        raw=task_file(obs__agentview_rgb=np.zeros((), np.uint8)),
    ),
    Case(
        "zero-size images",
        "prepare",
        (T, "demo_3/obs/agentview_rgb: shape (100, 0, 0, 3): images of zero size"),
        raw=task_file(obs__agentview_rgb=np.zeros((100, 0, 0, 3), np.uint8)),
    ),
    Case(
        "file name not valid UTF-8",
        "prepare",
        ("T\\udcff_demo.hdf5: the file name is not valid UTF-8",),
        raw=with_file(lambda path: os.rename(path, os.fsencode(path.parent) + b"/T\xff_demo.hdf5")),
    ),
    Case(
        "NaN state",
        "prepare",
        (T, "demo_3/obs/ee_pos: non-finite value nan at step 41"),
        raw=task_file(obs__ee_pos=_set((41, 2), np.nan)),
    ),
    Case(
        "inf state",
        "prepare",
        (T, "demo_3/robot_states: non-finite value inf at step 0"),
        raw=task_file(robot_states=_set((0, 4), np.inf)),
    ),
    Case(
        "-inf action",
        "prepare",
        (T, "demo_3/actions: non-finite value -inf at step 99"),
        raw=task_file(actions=_set((99, 6), -np.inf)),
    ),
    Case(
        "state shorter than actions",
        "prepare",
        (T, "demo_3/obs/joint_states: 99 steps, but actions has 100"),
        raw=task_file(obs__joint_states=lambda a: a[:99]),
    ),
    Case(
        "images shorter than actions",
        "prepare",
        (T, "demo_3/obs/agentview_rgb: shape (50, 32, 32, 3), but actions has 100 steps"),
        raw=task_file(obs__agentview_rgb=lambda a: a[:50]),
    ),
    Case(
        "zero-length episode",
        "prepare",
        (T, "demo_0/actions: empty episode (0 steps)"),
        raw=lambda r: write_libero(r / TASK, {"demo_0": {k: v[:0] for k, v in _demo().items()}}),
    ),
    Case(
        "one-frame episode",
        "prepare",
        ("no train episode (libero_90) survived", "prepare.min_steps=81", f"{T} demo_0 (1 steps)"),
        raw=lambda r: write_libero(r / TASK, {"demo_0": {k: v[:1] for k, v in _demo().items()}}),
    ),
    Case(
        "missing suite folder",
        "prepare",
        ("raw: suite 'libero_90' of prepare.train_suites not found", "this root holds libero_10"),
        raw=lambda r: write_libero(r / "raw/libero_10/E_demo.hdf5", {"demo_0": _demo()}),
    ),
    Case(
        "held-out suite missing",
        "prepare",
        ("raw: suite 'libero_goal' of prepare.eval_suites not found",),
        params={"prepare.eval_suites": ["libero_10", "libero_goal"]},
        raw=task_file(),
    ),
    Case(
        "LIBERO root missing",
        "prepare",
        ("raw: LIBERO root not found", "data.libero_root"),
        setup=lambda r: shutil.rmtree(r / "raw"),
    ),
    Case(
        "root without LIBERO suites",
        "prepare",
        ("raw: no LIBERO suite folder in it", "libero_90"),
        setup=lambda r: (
            shutil.rmtree(r / "raw"),
            write_libero(r / "raw/datasets/libero_90/E_demo.hdf5", {"demo_0": _demo()}),
        ),
    ),
    Case(
        "LeRobot column the mapping names is missing",
        "prepare",
        ("libero_90/data/chunk-000/episode_000000.parquet: episode_0/actions: missing column",),
        params={**LEROBOT, "data.lerobot.action": "actions"},
        raw=task_file(),
        setup=_as_lerobot(),
    ),
    Case(
        "LeRobot dataset of an unsupported version",
        "prepare",
        ("libero_90/meta/info.json: codebase_version: 'v1.6' is not supported",),
        params=LEROBOT,
        raw=task_file(),
        setup=_as_lerobot(lambda r: _lerobot_version(r, "v1.6")),
    ),
    Case(
        "LeRobot source on a LIBERO root",
        "prepare",
        ("raw: no LeRobot dataset in it", "<suite>/meta/info.json"),
        params=LEROBOT,
        raw=task_file(),
    ),
    Case(
        "suite without task files",
        "prepare",
        ("libero_90: no *.hdf5 task files", "prepare.train_suites"),
        raw=lambda r: (r / "raw/libero_90").mkdir(parents=True),
    ),
    Case(
        "a training task file linked into a held-out suite",
        "prepare",
        ("raw/libero_10/T_demo.hdf5: is the same task file as", "raw/libero_90/T_demo.hdf5"),
        raw=lambda root: [task_file()(root), (root / "raw/libero_10/T_demo.hdf5").symlink_to(root / TASK)],
    ),
    Case(
        "a training task file copied into a held-out suite",
        "prepare",
        ("raw/libero_10/T_demo.hdf5: is the same task file as", "a link or a copy"),
        raw=lambda root: [task_file()(root), shutil.copyfile(root / TASK, root / "raw/libero_10/T_demo.hdf5")],
    ),
    Case(
        "held-in demos take every training episode",
        "prepare",
        ("heldin_demos=1 and validation_demos=0 held back all 1",),
        raw=lambda root: write_libero(root / TASK, {"demo_0": _demo()}),
    ),
    _odd_instruction("put the café's 红色 cube on the plate 🍽", "put the café's 红色 cube on the plate 🍽"),
    _odd_instruction('"pick up\tthe\nred   cube"\x07', "pick up the red cube"),
    _odd_instruction("\x00\x1b   ", "T"),  # nothing printable left: the task name, as LIBERO's file names give
    # --- params of every stage
    Case("params not YAML", "prepare", ("params.yaml: not valid YAML",), setup=_write("params.yaml", "a: [1,\n")),
    Case("params not a mapping", "prepare", ("params.yaml: expected a mapping",), setup=_write("params.yaml", "- 1\n")),
    Case(
        "section missing", "prepare", ("section 'prepare' is missing",), setup=_write("params.yaml", "simulate: {}\n")
    ),
    Case("unknown simulate key", "simulate", ("simulate.demo_count",), params={"simulate.demo_count": 3}),
    Case(
        "simulate backend",
        "simulate",
        ("simulate.backend='unity'", "expected one of"),
        params={"simulate.backend": "unity"},
    ),
    Case(
        "simulate image size", "simulate", ("simulate.image_size=8", "must be >= 32"), params={"simulate.image_size": 8}
    ),
    Case("simulate steps", "simulate", ("simulate.min_steps=500",), params={"simulate.min_steps": 500}),
    Case("height not /16", "prepare", ("prepare.height=40", "multiple of 16"), params={"prepare.height": 40}),
    Case("width zero", "prepare", ("prepare.width=0", "multiple of 16"), params={"prepare.width": 0}),
    Case("width a string", "prepare", ("prepare.width", "wide"), params={"prepare.width": "wide"}),
    Case("frames one", "prepare", ("prepare.frames=1",), params={"prepare.frames": 1}),
    Case("unknown camera", "prepare", ("prepare.camera='frontview'",), params={"prepare.camera": "frontview"}),
    Case(
        "suites overlap", "prepare", ("prepare.eval_suites", "overlaps"), params={"prepare.eval_suites": ["libero_90"]}
    ),
    Case("ratio 0", "keyframes", ("keyframe_ratio=0", "(0, 1]"), params={"keyframe_ratio": 0}),
    Case("ratio 1.5", "keyframes", ("keyframe_ratio=1.5", "(0, 1]"), params={"keyframe_ratio": 1.5}),
    Case("ratio a string", "keyframes", ("keyframe_ratio='0.2'",), params={"keyframe_ratio": "0.2"}),
    Case("selection", "keyframes", ("keyframes.selection='random'",), params={"keyframes.selection": "random"}),
    Case(
        "state key",
        "keyframes",
        ("keyframes.state_keys=['ee_vel']", "unknown"),
        params={"keyframes.state_keys": ["ee_vel"]},
    ),
    Case("unknown loop key", "train_gap", ("train_gap.loop.epochs",), params={"train_gap.loop.epochs": 3}),
    Case("negative lr", "train_gap", ("train_gap.loop.lr=-0.001", "must be > 0"), params={"train_gap.loop.lr": -1e-3}),
    Case("zero steps", "train_interp", ("train_interp.loop.steps=0",), params={"train_interp.loop.steps": 0}),
    Case(
        "precision",
        "train_vae",
        ("train_vae.loop.mixed_precision='fp8'",),
        params={"train_vae.loop.mixed_precision": "fp8"},
    ),
    Case(
        "vae clip frames",
        "train_vae",
        ("train_vae.model.clip_frames=10", "1 + 8n"),
        params={"train_vae.model.clip_frames": 10},
    ),
    Case(
        "head dim",
        "train_generator",
        ("train_generator.model.attention_head_dim=24",),
        params={"train_generator.model.attention_head_dim": 24},
    ),
    Case("rollout batch", "rollout", ("rollout.batch_size=0",), params={"rollout.batch_size": 0}),
    Case(
        "gap widths of zero",
        "train_gap",
        ("train_gap.model.hidden_sizes=[0, 0]", "must be >= 1"),
        params={"train_gap.model.hidden_sizes": [0, 0]},
    ),
    Case(
        "gap width negative",
        "train_gap",
        ("train_gap.model.hidden_sizes=[-8, 16]",),
        params={"train_gap.model.hidden_sizes": [-8, 16]},
    ),
    Case(
        "generator without layers",
        "train_generator",
        ("train_generator.model.num_layers=0", "must be >= 1"),
        params={"train_generator.model.num_layers": 0},
    ),
    Case(
        "generator head width 0",
        "train_generator",
        ("train_generator.model.attention_head_dim=0",),
        params={"train_generator.model.attention_head_dim": 0},
    ),
    Case(
        "generator without text tokens",
        "train_generator",
        ("train_generator.model.max_text_tokens=0",),
        params={"train_generator.model.max_text_tokens": 0},
    ),
    Case(
        "infinite learning rate",
        "train_interp",
        ("train_interp.loop.lr=inf", "finite"),
        params={"train_interp.loop.lr": float("inf")},
    ),
    Case(
        "NaN gradient clip",
        "train_vae",
        ("train_vae.loop.max_grad_norm=nan", "finite"),
        params={"train_vae.loop.max_grad_norm": float("nan")},
    ),
    Case(
        "infinite guidance",
        "rollout",
        ("rollout.guidance_scale=inf", "finite"),
        params={"rollout.guidance_scale": float("inf")},
    ),
    Case("guidance below 1", "rollout", ("rollout.guidance_scale=0.5",), params={"rollout.guidance_scale": 0.5}),
    # --- weights named by params (the full profile's, absent here)
    Case(
        "full: ResNet-50 folder missing",
        "train_gap",
        ("train_gap.model.weights='weights/resnet-50': not found",),
        params={"train_gap.model.weights": "weights/resnet-50"},
    ),
    Case(
        "full: FILM weights missing",
        "train_interp",
        ("train_interp.model.weights='weights/film/film_net_style.safetensors': not found",),
        params={"train_interp.model.weights": "weights/film/film_net_style.safetensors"},
    ),
    Case(
        "full: CogVideoX VAE missing",
        "train_vae",
        ("train_vae.model.pretrained='weights/CogVideoX1.5-5B-I2V': not found",),
        params={"train_vae.model.pretrained": "weights/CogVideoX1.5-5B-I2V"},
    ),
    Case(
        "full: CogVideoX missing",
        "train_generator",
        ("train_generator.model.pretrained='weights/CogVideoX1.5-5B-I2V': not found",),
        params={"train_generator.model.pretrained": "weights/CogVideoX1.5-5B-I2V"},
    ),
    Case(
        "weights path escapes the repo",
        "train_gap",
        ("train_gap.model.weights='../../etc'", "must stay inside"),
        params={"train_gap.model.weights": "../../etc"},
    ),
    Case(
        "pickle weights file",
        "train_interp",
        ("train_interp.model.weights='weights/film.pt'", "only .safetensors"),
        params={"train_interp.model.weights": "weights/film.pt"},
        setup=_write("weights/film.pt", b"\x80\x04pickle"),
    ),
    # --- artifacts between stages
    Case(
        "prepared split truncated",
        "keyframes",
        ("prepared/train.h5: prepared split is not a readable HDF5",),
        setup=_write("prepared/train.h5", b"\x89HDF\r\n\x1a\n" + bytes(100)),
    ),
    Case(
        "prepared split foreign",
        "keyframes",
        ("prepared/train.h5: prepared split lacks frames",),
        setup=lambda r: write_libero(r / "prepared/train.h5", {"demo_0": _demo()}),
    ),
    Case(
        "key frames missing",
        "train_gap",
        ("keyframes/train.h5: key-frame selection not found",),
        setup=lambda r: _prepared(r),
    ),
    Case(
        "keyframes meta not JSON",
        "evaluate",
        ("keyframes/meta.json: not valid JSON",),
        setup=_write("keyframes/meta.json", "{k: 17"),
    ),
    Case("report videos per suite", "report", ("report.videos_per_suite=-1",), params={"report.videos_per_suite": -1}),
    Case("report before evaluate", "report", ("m.json: missing", "dvc repro")),
    Case(
        "report metrics not JSON",
        "report",
        ("m.json: not valid JSON",),
        setup=lambda r: [
            _write(rel, text)(r)
            for rel, text in (
                ("m.json", "{psnr"),
                ("t.json", "{}"),
                ("c.json", "{}"),
                ("rollout/rollout.h5", b""),
                ("prepared/eval.h5", b""),
                ("keyframes/eval.h5", b""),
                *(
                    (f"live/train_{m}/plots/metrics/loss.tsv", "step\tloss\n")
                    for m in ("vae", "generator", "gap", "interp")
                ),
            )
        ],
    ),
    Case(
        "report without a training curve",
        "report",
        ("live/train_vae/plots/metrics/loss.tsv: missing",),
        setup=lambda r: [
            _write(rel, "{}")(r)
            for rel in ("m.json", "t.json", "c.json", "rollout/rollout.h5", "prepared/eval.h5", "keyframes/eval.h5")
        ],
    ),
]


def _prepared(root: Path) -> None:
    from kw.data.config import PrepareConfig
    from kw.data.prepare import prepare_dataset

    write_libero(root / "src" / TASK, {"demo_0": _demo()})
    write_libero(root / "src/raw/libero_10/E_demo.hdf5", {"demo_0": _demo()})
    prepare_dataset(root / "src/raw", root / "prepared", PrepareConfig(height=32, width=32, eval_suites=["libero_10"]))


# -------------------------------------------------------------------------------------------------- runner
@pytest.fixture(scope="module")
def smoke_params() -> dict:
    params = yaml.safe_load(compose_params(["profile=smoke"], REPO / "conf"))
    params["prepare"].update(height=32, width=32, eval_suites=["libero_10"], on_bad_episode="raise")
    return params


def _load_stage(name: str):
    spec = importlib.util.spec_from_file_location(f"stage_{name}", REPO / "stages" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _apply(params: dict, dotted: str, value) -> None:
    *parents, leaf = dotted.split(".")
    node = params
    for p in parents:
        node = node[p]
    node[leaf] = value


def test_the_table_is_large_and_covers_every_stage():
    assert len(CASES) >= 60 and len({c.id for c in CASES}) == len(CASES)
    assert {c.stage for c in CASES} == set(ARGV)


@pytest.mark.parametrize("case", CASES, ids=str)
def test_bad_input_gives_one_clear_error(case, smoke_params, tmp_path, monkeypatch, capsys):
    import copy

    params = copy.deepcopy(smoke_params)
    for key, value in case.params.items():
        _apply(params, key, value)
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    if case.stage == "prepare":  # a good held-out file beside the training file under test
        write_libero(tmp_path / "raw/libero_10/E_demo.hdf5", {"demo_0": _demo()})
    if case.raw:
        case.raw(tmp_path)
    if case.setup:
        case.setup(tmp_path)
    before = {p for p in tmp_path.rglob("*")}
    monkeypatch.chdir(tmp_path)
    stage = _load_stage(case.stage)
    capsys.readouterr()
    if not case.expect:
        run_stage(case.stage, stage.main, ARGV[case.stage])
        case.check(tmp_path)
        return
    with pytest.raises(SystemExit) as exit_info:
        run_stage(case.stage, stage.main, ARGV[case.stage])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith(f"{case.stage}: error: ")]
    assert exit_info.value.code == 2, err
    assert len(errors) == 1 and "Traceback" not in err, err
    for text in case.expect:
        assert text in errors[0], (text, errors[0])
    left = {p for p in tmp_path.rglob("*")} - before
    assert not [p for p in left if p.name in OUTPUTS or ".tmp-" in p.name or ".old-" in p.name], left
