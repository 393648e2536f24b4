"""Reader for LIBERO demonstration files (the schema of the released HDF5 datasets).

Layout of one task file ``<root>/<suite>/<TASK>_demo.hdf5``::

    data.attrs: problem_info (JSON, key language_instruction), env_args (JSON), bddl_file_name
    data/demo_<i>/                          i = 0, 1, ... ; numbering may have gaps
        actions        (T, 7)  float    delta end-effector pose (3 pos, 3 rot) + gripper command (-1 open, +1 close)
        states         (T, S)  float    flattened simulator state (S depends on the scene)
        robot_states   (T, 9)  float    gripper_states (2) + ee_pos (3) + ee quaternion (4)
        rewards        (T,)    dones (T,)
        obs/agentview_rgb, obs/eye_in_hand_rgb   (T, H, W, 3) uint8, stored UPSIDE DOWN (OpenGL row order)
        obs/ee_pos (T,3)  obs/ee_ori (T,3)  obs/ee_states (T,6)  obs/gripper_states (T,2)  obs/joint_states (T,7)

Steps are indexed from 0 in recording order. Images are returned exactly as stored (upside down); turning them
upright is the prepare stage's job. Episodes are read one at a time: a suite is never loaded whole.
"""

from __future__ import annotations

import json
import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterable, Iterator, List, Optional, Sequence, Tuple

import h5py
import numpy as np

from kw.readers import guarded
from kw.errors import InputError

LIBERO_SUITES = ("libero_90", "libero_10", "libero_goal", "libero_object", "libero_spatial")
ACTION_DIM = 7
IMAGE_KEYS = ("agentview_rgb", "eye_in_hand_rgb")
# Low-dimensional per-step arrays: name -> (location inside the demo group, width).
STATE_KEYS: Dict[str, Tuple[str, int]] = {
    "ee_pos": ("obs/ee_pos", 3),
    "ee_ori": ("obs/ee_ori", 3),
    "ee_states": ("obs/ee_states", 6),
    "gripper_states": ("obs/gripper_states", 2),
    "joint_states": ("obs/joint_states", 7),
    "robot_states": ("robot_states", 9),
}
FILE_SUFFIX = ".hdf5"
# No action or robot state (metres, radians, gripper widths, normalised commands) comes near this; 1e306 is finite
# yet squares to inf in the key-frame distances.
MAX_ABS_VALUE = 1e6
_DEMO_RE = re.compile(r"^demo_(\d+)$")


class RawFormatError(InputError):
    """A raw file or episode (any source format) does not follow its layout; names the file, demo and key.
    ``prepare`` handles every subclass alike: fatal, or skipped with ``prepare.on_bad_episode=skip``."""

    def __init__(self, file: str | Path, demo: Optional[str], key: Optional[str], problem: str):
        self.file, self.demo, self.key, self.problem = str(file), demo, key, problem
        where = self.file + (f": {demo}" if demo else "") + ((f"/{key}" if demo else f": {key}") if key else "")
        super().__init__(f"{where}: {problem}")

    def __reduce__(self):  # rebuilt from its parts when raised in a reader process (kw.readers.guarded)
        return type(self), (self.file, self.demo, self.key, self.problem)


class LiberoFormatError(RawFormatError):
    """A LIBERO task file or demo does not follow the schema."""


@dataclass
class RawEpisode:
    """One demonstration as stored, from any source format. ``frames`` (T, H, W, 3) uint8 in the stored orientation
    (upside down in LIBERO's files); ``states[name]`` (T, D) float64."""

    source: str  # under the raw root: a LIBERO task file, or <LeRobot dataset folder>/episode_<index:06d>
    demo: str  # demo key, e.g. "demo_7" (LeRobot: "episode_7")
    suite: str
    task: str
    instruction: str
    actions: np.ndarray  # (T, 7) float64
    frames: np.ndarray  # (len(frame_steps), H, W, 3) uint8, as stored
    states: Dict[str, np.ndarray]  # name -> (T, D) float64
    frame_steps: np.ndarray  # (len(frames),) int64: the steps whose frames were read (all, unless selected)

    @property
    def num_steps(self) -> int:
        return int(self.actions.shape[0])


def task_name(path: str | Path) -> str:
    """``KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5`` -> ``KITCHEN_SCENE3_turn_on_the_stove``."""
    stem = Path(path).stem
    return stem[: -len("_demo")] if stem.endswith("_demo") else stem


def instruction_from_filename(path: str | Path) -> str:
    """LIBERO's fallback: the task name without its upper-case scene prefix, underscores as spaces."""
    words = task_name(path).split("_")
    while words and (words[0].isupper() or words[0].isdigit()) and len(words) > 1:
        words = words[1:]
    return " ".join(words).strip()


def _node(group: h5py.Group, key: str, path: Path, demo: Optional[str]):
    """``group[key]`` (``key`` may hold ``/``), or None when there is no such name. A name that is a dangling
    soft link, or an external link (data from a file DVC does not track), is a :class:`LiberoFormatError`:
    h5py would raise a bare KeyError for the first and follow the second."""
    node = group
    parts = key.split("/")
    for i, part in enumerate(parts):
        where = "/".join(parts[: i + 1]) if demo else key
        link = node.get(part, getlink=True)
        if link is None:
            return None
        if isinstance(link, h5py.ExternalLink):
            raise LiberoFormatError(
                path,
                demo,
                where,
                f"an external link to {link.filename}:{link.path}; external "
                "links are not followed (copy the data into the task file)",
            )
        try:
            node = node[part]
        except (KeyError, OSError, RuntimeError) as err:
            target = (
                f"a soft link to {link.path} that points nowhere"
                if isinstance(link, h5py.SoftLink)
                else f"unreadable ({err})"
            )
            raise LiberoFormatError(path, demo, where, target) from None
    return node


def _data_group(f: h5py.File, path: Path) -> h5py.Group:
    data = _node(f, "data", path, None)
    if not isinstance(data, h5py.Group):
        raise LiberoFormatError(path, None, "data", "missing group")
    return data


def read_instruction(f: h5py.File, path: Path) -> str:
    """``problem_info.language_instruction`` (surrounding quotes and extra spaces removed), else the file name."""
    raw = _data_group(f, path).attrs.get("problem_info")
    if raw is None:
        return instruction_from_filename(path)
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    try:
        info = json.loads(str(raw))
    except json.JSONDecodeError as err:
        raise LiberoFormatError(path, None, "data.attrs[problem_info]", f"not valid JSON ({err})") from None
    text = info.get("language_instruction") if isinstance(info, dict) else None
    if not isinstance(text, str) or not normalise_instruction(text):
        return instruction_from_filename(path)
    return normalise_instruction(text)


def normalise_instruction(text: str) -> str:
    """Surrounding quotes dropped, control characters made spaces, runs of white space collapsed; any other
    Unicode (accents, CJK, emoji) is kept as written."""
    text = "".join(" " if unicodedata.category(c)[0] == "C" else c for c in text)
    return " ".join(text.strip().strip('"').split())


def demo_keys(f: h5py.File, path: Path) -> list:
    """Demo group names sorted by their number (``demo_2`` before ``demo_10``); gaps are allowed."""
    names = list(_data_group(f, path).keys())
    odd = [k for k in names if not isinstance(k, str)]  # h5py gives bytes for a name that is not UTF-8
    if odd:
        raise LiberoFormatError(path, None, "data", f"a member name that is not UTF-8 ({odd[0]!r}): a corrupt file?")
    keys = [k for k in names if _DEMO_RE.match(k)]
    return sorted(keys, key=lambda k: int(_DEMO_RE.match(k).group(1)))


def _read(
    group: h5py.Group,
    key: str,
    path: Path,
    demo: str,
    shape_tail: Tuple[int, ...],
    kind: str,
    rows: Optional[np.ndarray] = None,
) -> np.ndarray:
    node = _node(group, key, path, demo)
    if node is None:
        raise LiberoFormatError(path, demo, key, "missing")
    if not isinstance(node, h5py.Dataset):
        raise LiberoFormatError(path, demo, key, "expected a dataset, found a group")
    if node.ndim != 1 + len(shape_tail) or any(t is not None and s != t for s, t in zip(node.shape[1:], shape_tail)):
        want = "(T, " + ", ".join("*" if t is None else str(t) for t in shape_tail) + ")"
        raise LiberoFormatError(path, demo, key, f"shape {node.shape}, expected {want}")
    if kind == "uint8" and node.dtype != np.uint8:
        raise LiberoFormatError(path, demo, key, f"dtype {node.dtype}, expected uint8")
    if kind == "float" and not (np.issubdtype(node.dtype, np.floating) or np.issubdtype(node.dtype, np.integer)):
        raise LiberoFormatError(path, demo, key, f"dtype {node.dtype}, expected a real number type")
    try:
        if rows is None:
            data = node[()]
        else:  # one read per row: h5py's fancy indexing is ~70x slower for a list of rows
            data = np.empty((len(rows), *node.shape[1:]), dtype=node.dtype)
            for j, i in enumerate(rows):
                data[j] = node[int(i)]
    except OSError as err:  # a chunk past the end of a truncated file, a bad checksum, ...
        raise LiberoFormatError(path, demo, key, f"unreadable data ({err})") from None
    if kind == "float":
        data = data.astype(np.float64, copy=False)
        problem = value_problem(data)
        if problem:
            raise LiberoFormatError(path, demo, key, problem)
    if kind == "uint8" and 0 in node.shape[1:]:
        raise LiberoFormatError(path, demo, key, f"shape {node.shape}: images of zero size")
    return data


def value_problem(data: np.ndarray) -> Optional[str]:
    """What is wrong with a ``(T, D)`` float64 action or state array, or None: a non-finite value, or one beyond
    :data:`MAX_ABS_VALUE` (finite, but no robot quantity, and it would overflow the key-frame distances)."""
    bad = ~np.isfinite(data)
    if bad.any():
        return f"non-finite value {data[bad][0]} at step {int(np.argwhere(bad)[0][0])}"
    bad = np.abs(data) > MAX_ABS_VALUE
    if bad.any():
        return f"value {data[bad][0]:g} at step {int(np.argwhere(bad)[0][0])} is beyond +-{MAX_ABS_VALUE:g}"
    return None


def _demo_group(f: h5py.File, path: Path, demo: str) -> h5py.Group:
    data = _data_group(f, path)
    try:
        g = _node(data, demo, path, None)
    except LiberoFormatError as err:  # about this demo, not the file
        raise LiberoFormatError(path, demo, None, err.problem) from None
    if not isinstance(g, h5py.Group):
        raise LiberoFormatError(path, demo, None, "missing" if g is None else "expected a group")
    return g


def demo_steps(f: h5py.File, path: Path, demo: str) -> int:
    """The step count of one demo (its ``actions`` rows), read from the metadata alone."""
    node = _node(_demo_group(f, path, demo), "actions", path, demo)
    if not isinstance(node, h5py.Dataset) or node.ndim < 1:
        raise LiberoFormatError(path, demo, "actions", "missing" if node is None else "expected a (T, 7) dataset")
    return int(node.shape[0])


def read_episode(
    f: h5py.File,
    path: Path,
    suite: str,
    demo: str,
    instruction: str,
    camera: str = "agentview_rgb",
    select_frames: Optional[Callable[[np.ndarray], np.ndarray]] = None,
) -> RawEpisode:
    """Read and validate one demo group of an open LIBERO file.

    ``select_frames(actions)`` may return the sorted steps whose images are needed (images dominate the I/O),
    so only those are read; by default all are.
    """
    if camera not in IMAGE_KEYS:
        raise ValueError(f"camera {camera!r}: expected one of {IMAGE_KEYS}")
    g = _demo_group(f, path, demo)
    actions = _read(g, "actions", path, demo, (ACTION_DIM,), "float")
    steps = actions.shape[0]
    if steps == 0:
        raise LiberoFormatError(path, demo, "actions", "empty episode (0 steps)")
    states = {name: _read(g, loc, path, demo, (width,), "float") for name, (loc, width) in STATE_KEYS.items()}
    for name, arr in states.items():
        if arr.shape[0] != steps:
            raise LiberoFormatError(path, demo, STATE_KEYS[name][0], f"{arr.shape[0]} steps, but actions has {steps}")
    image_key = f"obs/{camera}"
    image = _node(g, image_key, path, demo)
    if isinstance(image, h5py.Dataset) and image.shape[:1] != (steps,):  # a scalar has no steps at all
        raise LiberoFormatError(path, demo, image_key, f"shape {image.shape}, but actions has {steps} steps")
    rows = np.arange(steps) if select_frames is None else np.asarray(select_frames(actions), dtype=np.int64)
    frames = _read(g, image_key, path, demo, (None, None, 3), "uint8", None if select_frames is None else rows)
    return RawEpisode(
        source=str(path),
        demo=demo,
        suite=suite,
        task=task_name(path),
        instruction=instruction,
        actions=actions,
        frames=frames,
        states=states,
        frame_steps=rows,
    )


def open_task_file(path: str | Path) -> h5py.File:
    """Open a LIBERO task file read-only; a non-HDF5 or truncated file raises :class:`LiberoFormatError`."""
    path = Path(path)
    try:
        return h5py.File(path, "r")
    except (OSError, ValueError) as err:
        raise LiberoFormatError(path, None, None, f"not a readable HDF5 file (truncated or corrupt?): {err}") from None


def _cached_task_file(path: Path) -> h5py.File:
    return guarded.cached(("libero", str(path)), lambda: open_task_file(path))


def task_file_contents(path: str | Path) -> Tuple[str, list]:
    """``(instruction, demo keys)`` of a task file, which stays open in this process for
    :func:`read_task_episode` (:func:`kw.readers.guarded.cached`) until :func:`close_task_file`. With the next two,
    the calls a :class:`kw.readers.guarded.GuardedWorker` makes for ``prepare``."""
    path = Path(path)
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise LiberoFormatError(
            path,
            None,
            None,
            "the file name is not valid UTF-8 (the prepared split records it as text); rename the file",
        ) from None
    f = _cached_task_file(path)
    try:
        return read_instruction(f, path), demo_keys(f, path)
    except (OSError, RuntimeError) as err:  # h5py's word for corrupt metadata (a heap, a B-tree)
        raise LiberoFormatError(path, None, None, f"unreadable metadata ({err})") from None


def read_task_episode(
    path: str | Path,
    suite: str,
    demo: str,
    instruction: str,
    camera: str = "agentview_rgb",
    select_frames: Optional[Callable[[np.ndarray], np.ndarray]] = None,
) -> RawEpisode:
    """:func:`read_episode` on the task file :func:`task_file_contents` opened (reopened if this process is new)."""
    path = Path(path)
    try:
        return read_episode(_cached_task_file(path), path, suite, demo, instruction, camera, select_frames)
    except (OSError, RuntimeError) as err:
        raise LiberoFormatError(path, demo, None, f"unreadable metadata ({err})") from None


def task_file_steps(path: str | Path) -> Tuple[str, list, list]:
    """``(instruction, demo keys, step count of each demo)`` of a task file (``kw inspect``)."""
    path = Path(path)
    instruction, demos = task_file_contents(path)
    f = _cached_task_file(path)
    try:
        return instruction, demos, [demo_steps(f, path, d) for d in demos]
    finally:
        close_task_file(path)


def close_task_file(path: str | Path) -> None:
    guarded.forget(("libero", str(Path(path))))


def iter_task_episodes(path: str | Path, suite: str, camera: str = "agentview_rgb") -> Iterator[RawEpisode]:
    """Yield the demos of one task file in demo-number order, one at a time."""
    path = Path(path)
    with open_task_file(path) as f:
        instruction = read_instruction(f, path)
        for demo in demo_keys(f, path):
            yield read_episode(f, path, suite, demo, instruction, camera)


def suite_files(root: str | Path, suite: str) -> list:
    """Task files of one suite folder, sorted by name."""
    folder = Path(root) / suite
    if not folder.is_dir():
        raise LiberoFormatError(folder, None, None, f"suite folder {suite!r} not found under {root}")
    return sorted(p for p in folder.iterdir() if p.suffix == FILE_SUFFIX)


def check_root(root: str | Path, splits: Dict[str, Sequence[str]]) -> None:
    """One clear error unless ``root`` is a LIBERO datasets folder holding every suite ``splits`` names.

    ``splits`` maps a split's param (``prepare.train_suites``) to its suites. The layout, as downloaded:
    ``<root>/libero_90/*_demo.hdf5``, ``<root>/libero_10/...``; a root may hold only some of the five suites.
    """
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: LIBERO root not found (data.libero_root: the folder holding libero_90/, ...)")
    present = [s for s in LIBERO_SUITES if (root / s).is_dir()]
    if not present:
        raise InputError(
            f"{root}: no LIBERO suite folder in it (expected some of {', '.join(LIBERO_SUITES)}: "
            "point data.libero_root at LIBERO's datasets folder)"
        )
    for param, suites in splits.items():
        for suite in suites:
            if suite not in present:
                raise InputError(f"{root}: suite {suite!r} of {param} not found (this root holds {', '.join(present)})")
            if not suite_files(root, suite):
                raise InputError(f"{root / suite}: no *{FILE_SUFFIX} task files (suite {suite!r} of {param})")
    check_distinct_files([path for suites in splits.values() for _, path in iter_suites(root, suites)])


def check_distinct_files(paths: Sequence[Path]) -> None:
    """One clear error if two of ``paths`` are one file (a symlink, a hard link, or a copy byte for byte): its demos
    would then be read twice, into training and into a suite that tests it. Copies are compared only between
    files of equal size, so a real dataset is not read twice."""
    import filecmp

    def same(a: Path, b: Path) -> None:
        raise InputError(
            f"{b}: is the same task file as {a} (a link or a copy): each task file may sit in one suite "
            "only, or its demos are both trained on and tested"
        )

    by_identity: Dict[tuple, Path] = {}
    by_size: Dict[int, List[Path]] = {}
    for path in paths:
        stat = path.stat()
        identity = (stat.st_dev, stat.st_ino)
        if identity in by_identity:
            same(by_identity[identity], path)
        by_identity[identity] = path
        for other in by_size.setdefault(stat.st_size, []):
            if filecmp.cmp(other, path, shallow=False):
                same(other, path)
        by_size[stat.st_size].append(path)


def iter_suites(root: str | Path, suites: Sequence[str]) -> Iterator[Tuple[str, Path]]:
    """(suite, task file) pairs in a deterministic order."""
    for suite in suites:
        for path in suite_files(root, suite):
            yield suite, path


def write_task_file(
    path: str | Path,
    instruction: str,
    problem_name: str,
    env_args: dict,
    bddl_file_name: str,
    demos: Iterable[Tuple[int, Dict[str, np.ndarray]]],
    extra_attrs: Optional[dict] = None,
) -> int:
    """Write one LIBERO task file; ``demos`` yields ``(number, arrays)`` with the schema's keys (images upside
    down, ``obs/...`` paths) plus any extras; ``extra_attrs`` values are stored on ``data`` as JSON.

    Images get one gzip chunk per frame, so a reader fetches only the frames it keeps. Returns the demo count.
    """
    count = 0
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["problem_info"] = json.dumps({"language_instruction": instruction, "problem_name": problem_name})
        data.attrs["env_args"] = json.dumps(env_args)
        data.attrs["bddl_file_name"] = bddl_file_name
        for key, value in (extra_attrs or {}).items():
            data.attrs[key] = json.dumps(value)
        for number, arrays in demos:
            g = data.create_group(f"demo_{number}")
            g.attrs["num_samples"] = len(arrays["actions"])
            for key, value in arrays.items():
                image = dict(compression="gzip", compression_opts=1, chunks=(1, *value.shape[1:]))
                g.create_dataset(key, data=value, **(image if value.ndim == 4 else {}))
            count += 1
    return count


def gapped_demo_numbers(count: int, task_index: int) -> list:
    """``count`` demo numbers for a generated file; one value is skipped (real LIBERO files have such gaps)
    when there are at least 3, at a position that varies with ``task_index``."""
    numbers = list(range(count + (1 if count >= 3 else 0)))
    if count >= 3:
        numbers.pop(1 + task_index % (len(numbers) - 2))
    return numbers
