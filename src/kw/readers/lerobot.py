"""Reader for LeRobot-format datasets (``LeRobotDataset`` v2.0, v2.1 and v3.0), as the episodes ``prepare`` reads.

A LeRobot root holds one dataset per LIBERO suite, as LIBERO's own layout holds one folder per suite::

    <root>/libero_90/      a LeRobot dataset (meta/info.json, ...)
    <root>/libero_10/      ...

One dataset, by version (``meta/info.json`` ``codebase_version``; paths are ``info.json``'s templates)::

    v2.x  meta/info.json, meta/episodes.jsonl (episode_index, tasks, length), meta/tasks.jsonl (task_index, task)
          data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet            one episode per file
          videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4   (episode_chunk = index //
                                                                                          chunks_size)
    v3.0  meta/info.json, meta/episodes/chunk-*/file-*.parquet (episode_index, length, data/chunk_index,
          data/file_index, dataset_from_index, dataset_to_index, videos/<key>/{chunk_index, file_index,
          from_timestamp}), meta/tasks.parquet (task -> task_index)
          data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet       many episodes per file (rows
                                                                            dataset_from_index..dataset_to_index
                                                                            of the dataset, by its ``index`` column)
          videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4   many episodes per file, each from
                                                                                   its from_timestamp

Per data row (one step): ``timestamp`` (s, from the episode's start), ``frame_index``, ``episode_index``, ``index``,
``task_index``, and the features. Images are either ``dtype: image`` (encoded PNG/JPEG bytes in the parquet
row, a ``{bytes, path}`` struct) or ``dtype: video`` (frames of an mp4, any codec PyAV's FFmpeg decodes: AV1 is
LeRobot's default, H.264 common). Step ``i``'s frame is the video frame nearest to ``from_timestamp +
timestamp[i]``; further than LeRobot's tolerance (1e-4 s) is an error.

Checked before any episode is read, each a :class:`LerobotFormatError` naming the file and key: ``info.json``'s schema
(types, ranges, path templates and their placeholders, paths inside the dataset folder: :mod:`kw.readers.lerobot_info`);
the tasks table (each ``task_index`` a non-negative integer, listed once, each task a non-empty string, so a null
task does not become the instruction "None"); the episode table (indices, lengths and row ranges non-negative
integers, each episode listed once, so none is prepared twice).

Which columns become our episode fields is the documented, overridable mapping ``data.lerobot``
(:class:`kw.readers.lerobot_keys.LerobotKeys`): LIBERO's camera names -> image features, our state names ->
``column`` or ``column[a:b]`` (a slice of a vector feature), and the action column (a slice too). The
instruction is the first step's task string (``task_index`` through the tasks table). Images are returned as
stored: LeRobot's LIBERO conversions are usually upright already, so set ``prepare.flip=none`` for them (LIBERO's
own files are upside down, hence the default ``rot180``).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from kw.readers.lerobot_keys import parse_column
from kw.readers.libero import ACTION_DIM, LIBERO_SUITES, RawEpisode, value_problem
from kw.readers.lerobot_info import DEFAULT_CHUNKS_SIZE, INFO, LerobotFormatError, format_path, read_info, video_keys
from kw.readers.media import decode_images, decode_video_frames
from kw.errors import InputError

# Per-row columns every LeRobot dataset has (lerobot.datasets.utils.DEFAULT_FEATURES)
TIMESTAMP, INDEX, TASK_INDEX = "timestamp", "index", "task_index"
# v3.0 episode-table columns
EPISODE_INDEX, LENGTH, FROM_INDEX, TO_INDEX = "episode_index", "length", "dataset_from_index", "dataset_to_index"
DATA_CHUNK, DATA_FILE = "data/chunk_index", "data/file_index"
VIDEO_FIELDS = ("chunk_index", "file_index", "from_timestamp")  # as videos/<key>/<field>


@dataclass(frozen=True)
class EpisodeEntry:
    """Where one episode lives: its data file and row range, and per video feature its file and start time."""

    index: int  # episode_index
    length: int  # steps
    data_file: Path
    rows: Optional[Tuple[int, int]]  # dataset `index` range [from, to) inside data_file; None: the whole file (v2)
    videos: Dict[str, Tuple[Path, float]]  # feature -> (mp4, from_timestamp in seconds)


class LerobotDataset:
    """One LeRobot dataset folder: its ``info.json``, tasks and episode table (episodes are read one at a time)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.info = read_info(self.root)  # its schema checked (kw.readers.lerobot_info)
        self.version: str = self.info["codebase_version"]
        self.fps = float(self.info["fps"])
        self.features: Dict[str, dict] = self.info["features"]
        self.video_keys: List[str] = video_keys(self.info)
        self.tasks = self._read_tasks()
        self.episodes = self._read_v3_episodes() if self.version == "v3.0" else self._read_v2_episodes()
        self._cached: tuple = (None, None, None)  # (data file, columns, table): the last one read

    # -- metadata -------------------------------------------------------------------------------------------------
    def _template(self, key: str, **fields) -> Path:
        return format_path(self.root, self.root / INFO, key, self.info[key], fields)

    def _read_tasks(self) -> Dict[int, str]:
        """task_index -> task: each index once, each task a non-empty string (a null one would become the
        instruction "None")."""
        if self.version == "v3.0":
            path = self.root / "meta" / "tasks.parquet"
            table = _read_parquet_table(path, None).to_pandas()
            if TASK_INDEX not in table.columns:
                raise LerobotFormatError(path, None, TASK_INDEX, "missing")
            # LeRobot writes the task strings as the frame's index (restored from pandas' metadata); without that
            # metadata the index comes back as __index_level_0__ or as a plain range (no strings: an error)
            names = (
                table["task"]
                if "task" in table.columns
                else table["__index_level_0__"]
                if "__index_level_0__" in table.columns
                else table.index.to_series()
            )
            if not any(isinstance(t, str) for t in names):
                raise LerobotFormatError(
                    path, None, "task", "no task strings (expected them as the index or a 'task' column)"
                )
            if table[TASK_INDEX].dtype.kind not in "iu":  # a nullable Int64 is "i": its nulls are checked below
                raise LerobotFormatError(path, None, TASK_INDEX, f"type {table[TASK_INDEX].dtype}, expected integers")
            names = [None if isinstance(t, float) and math.isnan(t) else t for t in names]  # pandas' null string
            rows = [(f"row {n}", i, t) for n, (i, t) in enumerate(zip(table[TASK_INDEX].tolist(), names))]
        else:
            path = self.root / "meta" / "tasks.jsonl"
            rows = [(f"line {n}", row[TASK_INDEX], row["task"]) for n, row in _jsonl(path, (TASK_INDEX, "task"))]
        tasks: Dict[int, str] = {}
        where: Dict[int, str] = {}
        for at, index, task in rows:
            if not _is_count(index):
                raise LerobotFormatError(path, None, at, f"task_index {_shown(index)}, expected a non-negative integer")
            if not isinstance(task, str) or not task.strip():
                raise LerobotFormatError(
                    path,
                    None,
                    at,
                    f"task {_shown(task)} (task_index {index}), expected the task's instruction (a non-empty string)",
                )
            if index in tasks:
                raise LerobotFormatError(path, None, at, f"task_index {index} is listed twice (also {where[index]})")
            tasks[index], where[index] = task, at
        return tasks

    def _read_v2_episodes(self) -> List[EpisodeEntry]:
        path = self.root / "meta" / "episodes.jsonl"
        chunk = self.info.get("chunks_size", DEFAULT_CHUNKS_SIZE)
        entries, seen = [], {}
        for number, row in _jsonl(path, (EPISODE_INDEX, LENGTH)):
            at = f"line {number}"
            for key in (EPISODE_INDEX, LENGTH):
                if not _is_count(row[key]):
                    raise LerobotFormatError(
                        path, None, at, f"{key} {_shown(row[key])}, expected a non-negative integer"
                    )
            tasks = row.get("tasks", [])
            if not isinstance(tasks, list) or not all(isinstance(t, str) and t.strip() for t in tasks):
                raise LerobotFormatError(path, None, at, f"tasks {tasks!r}, expected a list of task strings")
            i = row[EPISODE_INDEX]
            if i in seen:
                raise LerobotFormatError(path, None, at, _twice(i, seen[i]))
            seen[i] = at
            fields = {"episode_chunk": i // chunk, "episode_index": i}
            videos = {k: (self._template("video_path", video_key=k, **fields), 0.0) for k in self.video_keys}
            entries.append(EpisodeEntry(i, row[LENGTH], self._template("data_path", **fields), None, videos))
        return sorted(entries, key=lambda e: e.index)

    def _read_v3_episodes(self) -> List[EpisodeEntry]:
        folder = self.root / "meta" / "episodes"
        files = sorted(folder.glob("chunk-*/file-*.parquet"))
        if not files:
            raise LerobotFormatError(folder, None, None, "no chunk-*/file-*.parquet episode tables")
        needed = [EPISODE_INDEX, LENGTH, DATA_CHUNK, DATA_FILE, FROM_INDEX, TO_INDEX]
        needed += [f"videos/{k}/{f}" for k in self.video_keys for f in VIDEO_FIELDS]
        entries, seen = [], {}
        for path in files:
            names = _read_parquet_schema(path, None).names
            for key in needed:
                if key not in names:
                    raise LerobotFormatError(path, None, key, "missing")
            table = _read_parquet_table(path, None, needed)  # not the stats/* columns
            values = {k: _counts(table, k, path, integers=not k.endswith("/from_timestamp")) for k in needed}
            for row in range(table.num_rows):
                at = f"row {row}"
                i, first, last = (values[k][row] for k in (EPISODE_INDEX, FROM_INDEX, TO_INDEX))
                if i in seen:
                    raise LerobotFormatError(path, None, EPISODE_INDEX, f"{at}: {_twice(i, seen[i])}")
                seen[i] = f"{path.relative_to(self.root).as_posix()} {at}"
                if last < first:
                    raise LerobotFormatError(path, None, TO_INDEX, f"{at}: {last} < {FROM_INDEX} {first}")
                data = self._template(
                    "data_path", chunk_index=values[DATA_CHUNK][row], file_index=values[DATA_FILE][row]
                )
                videos = {
                    k: (
                        self._template(
                            "video_path",
                            video_key=k,
                            chunk_index=values[f"videos/{k}/chunk_index"][row],
                            file_index=values[f"videos/{k}/file_index"][row],
                        ),
                        float(values[f"videos/{k}/from_timestamp"][row]),
                    )
                    for k in self.video_keys
                }
                entries.append(EpisodeEntry(i, values[LENGTH][row], data, (first, last), videos))
        return sorted(entries, key=lambda e: e.index)

    # -- one episode ------------------------------------------------------------------------------------------------
    def read_episode(
        self,
        entry: EpisodeEntry,
        suite: str,
        cameras: Mapping[str, str],
        camera: str,
        states: Mapping[str, str],
        action: str,
        select_frames: Optional[Callable[[np.ndarray], np.ndarray]] = None,
    ) -> RawEpisode:
        """Read and validate one episode as a :class:`RawEpisode`.

        ``cameras`` maps LIBERO camera names to image features and ``camera`` picks one; ``states`` maps our state
        names to ``column`` / ``column[a:b]``; ``select_frames(actions)`` may return the sorted steps whose images
        are needed (only those are decoded). ``source`` is ``<dataset folder>/episode_<index:06d>`` (no file of that
        name: the evaluation finds no object tracks for it), ``demo`` is ``episode_<index>``.
        """
        demo = f"episode_{entry.index}"
        where = entry.data_file
        if camera not in cameras:
            raise InputError(f"prepare.camera={camera!r}: not in data.lerobot.cameras ({', '.join(cameras)})")
        image = cameras[camera]
        if image not in self.features:
            raise LerobotFormatError(
                self.root / INFO,
                None,
                image,
                f"no such feature (data.lerobot.cameras.{camera}; the dataset has {', '.join(self.features)})",
            )
        is_video = self.features[image].get("dtype") == "video"
        action_column, action_part = parse_column(action)
        columns = [action_column, TASK_INDEX, TIMESTAMP, *(parse_column(spec)[0] for spec in states.values())]
        table = self._rows(entry, demo, columns + ([] if is_video else [image]))
        actions = _vectors(table, action_column, action_part, where, demo)
        if len(actions) == 0:
            raise LerobotFormatError(where, demo, action, "empty episode (0 steps)")
        if actions.shape[1] != ACTION_DIM:
            raise LerobotFormatError(where, demo, action, f"width {actions.shape[1]}, expected {ACTION_DIM}")
        state_arrays = {}
        for name, spec in states.items():
            column, part = parse_column(spec)
            state_arrays[name] = _vectors(table, column, part, where, demo)
        task = _column(table, TASK_INDEX, where, demo)[0].as_py()  # the first step's task names the episode
        if task not in self.tasks:
            raise LerobotFormatError(where, demo, TASK_INDEX, f"{task} is not in the tasks table")
        rows = np.arange(len(actions)) if select_frames is None else np.asarray(select_frames(actions), np.int64)
        if is_video:
            times = _vectors(table, TIMESTAMP, None, where, demo)[:, 0]
            path, start = entry.videos[image]
            frames = decode_video_frames(
                path, start + times[rows], lambda file, problem: LerobotFormatError(file, demo, image, problem)
            )
        else:
            cells = _column(table, image, where, demo)
            encoded = [_image_bytes(cells[int(i)].as_py()) for i in rows]
            frames = decode_images(encoded, lambda problem: LerobotFormatError(where, demo, image, problem))
        instruction = self.tasks[task]
        return RawEpisode(
            source=str(self.root / f"episode_{entry.index:06d}"),
            demo=demo,
            suite=suite,
            task=re.sub(r"[^0-9a-z]+", "_", instruction.lower()).strip("_"),
            instruction=instruction,
            actions=actions,
            frames=frames,
            states=state_arrays,
            frame_steps=rows,
        )

    def _rows(self, entry: EpisodeEntry, demo: str, columns: Sequence[str]):
        """The episode's rows of ``columns`` (those present: a missing one is reported by its reader). A v3 file holds
        many episodes, read in order: the last file read is kept, so each is read once."""
        import pyarrow.compute as pc

        wanted = tuple(dict.fromkeys([*columns, INDEX]))
        if self._cached[:2] != (entry.data_file, wanted):
            schema = _read_parquet_schema(entry.data_file, demo)
            present = [c for c in wanted if c in schema.names]
            self._cached = (entry.data_file, wanted, _read_parquet_table(entry.data_file, demo, present))
        table = self._cached[2]
        if entry.rows is not None:  # an episode's rows are contiguous in its file, in index order
            index = _column(table, INDEX, entry.data_file, demo)
            first = pc.index(index, entry.rows[0]).as_py()
            count = entry.rows[1] - entry.rows[0]  # compared first below: a range of 10**12 rows is not built
            table = table.slice(first, count) if first >= 0 else table.slice(0, 0)
            got = _column(table, INDEX, entry.data_file, demo).to_numpy()
            if first < 0 or len(got) != count or not np.array_equal(got, np.arange(*entry.rows)):
                raise LerobotFormatError(
                    entry.data_file,
                    demo,
                    INDEX,
                    f"rows {entry.rows[0]}..{entry.rows[1] - 1} "
                    "(the episode table's dataset_from/to_index) are not contiguous in the file",
                )
        if table.num_rows != entry.length:
            raise LerobotFormatError(
                entry.data_file, demo, None, f"{table.num_rows} rows, but the episode table says {entry.length} steps"
            )
        return table


def _image_bytes(cell) -> Optional[bytes]:
    """The encoded image of one ``dtype: image`` cell: HF datasets' ``{bytes, path}`` struct, or raw bytes."""
    return cell.get("bytes") if isinstance(cell, dict) else cell


def state_widths(info: dict, states: Mapping[str, str], where: Path) -> Dict[str, int]:
    """Our state name -> its width, from ``info.json``'s feature shapes and the mapping's slices
    (``data.lerobot.states``); a slice outside the feature, or an empty one, is an error naming the mapping's entry."""
    features = info.get("features", {})
    widths = {}
    for name, spec in states.items():
        column, part = parse_column(spec)
        if column not in features:
            raise LerobotFormatError(
                where,
                None,
                column,
                f"no such feature (data.lerobot.states.{name}; the dataset has {', '.join(features)})",
            )
        width = math.prod(features[column].get("shape", [1]))  # info.json's schema: a list of integers
        if part is not None:
            start, stop = part.start or 0, width if part.stop is None else part.stop
            if not 0 <= start < stop <= width:
                raise LerobotFormatError(
                    where,
                    None,
                    column,
                    f"data.lerobot.states.{name}={spec!r}: the slice must select 1..{width} of its {width} values",
                )
            width = stop - start
        widths[name] = width
    return widths


def _vectors(table, column: str, part: Optional[slice], path: Path, demo: str) -> np.ndarray:
    """``(T, D) float64`` from a scalar or fixed-width list column, sliced by ``part``; a non-finite or absurd value
    is an error."""
    import pyarrow as pa

    values = _column(table, column, path, demo).combine_chunks()
    if values.null_count:
        step = int(np.flatnonzero(values.is_null().to_numpy(zero_copy_only=False))[0])
        raise LerobotFormatError(path, demo, column, f"null at step {step}")
    if pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type) or pa.types.is_large_list(values.type):
        lengths = (
            set(values.value_lengths().to_pylist())
            if not pa.types.is_fixed_size_list(values.type)
            else {values.type.list_size}
        )
        if len(lengths) > 1:
            raise LerobotFormatError(path, demo, column, f"rows of different widths {sorted(lengths)}")
        width = lengths.pop() if lengths else 0
        data = np.asarray(values.flatten().to_numpy(zero_copy_only=False), np.float64).reshape(len(values), width)
    elif pa.types.is_floating(values.type) or pa.types.is_integer(values.type):
        data = np.asarray(values.to_numpy(zero_copy_only=False), np.float64)[:, None]
    else:
        raise LerobotFormatError(path, demo, column, f"type {values.type}, expected numbers or a list of numbers")
    if part is not None:
        start, stop = part.start or 0, data.shape[1] if part.stop is None else part.stop
        if not 0 <= start < stop <= data.shape[1]:
            raise LerobotFormatError(
                path,
                demo,
                column,
                f"slice [{part.start or ''}:{part.stop or ''}] does not fit its width {data.shape[1]} (data.lerobot)",
            )
        data = data[:, part]
    problem = value_problem(data)  # non-finite, or beyond any robot quantity: the LIBERO reader's rule
    if problem:
        raise LerobotFormatError(path, demo, column, problem)
    return data


def _column(table, name: str, path: Path, demo: str):
    if name not in table.column_names:
        raise LerobotFormatError(path, demo, name, "missing column")
    return table.column(name)


def _parquet(path: Path, demo: Optional[str], read: Callable):
    """``read(path)`` with pyarrow (a table or a schema); a missing or unreadable file is a format error."""
    import pyarrow as pa

    if not path.is_file():
        raise LerobotFormatError(path, demo, None, "parquet file not found")
    try:
        return read(path)
    except (OSError, pa.ArrowException) as err:
        raise LerobotFormatError(path, demo, None, f"not a readable parquet file ({err})") from None


def _read_parquet_table(path: Path, demo: Optional[str], columns: Optional[Sequence[str]] = None):
    import pyarrow.parquet as pq

    return _parquet(path, demo, lambda p: pq.read_table(p, columns=None if columns is None else list(columns)))


def _read_parquet_schema(path: Path, demo: Optional[str]):
    import pyarrow.parquet as pq

    return _parquet(path, demo, pq.read_schema)


def _jsonl(path: Path, keys: Sequence[str]) -> Iterator[Tuple[int, dict]]:
    """``(line number, row)`` of a JSON-lines file whose rows are objects with ``keys``."""
    if not path.is_file():
        raise LerobotFormatError(path, None, None, "not found")
    try:
        lines = path.read_text().splitlines()
    except (OSError, ValueError) as err:  # ValueError: not UTF-8
        raise LerobotFormatError(path, None, None, f"unreadable ({err})") from None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (ValueError, RecursionError) as err:
            raise LerobotFormatError(path, None, f"line {number}", f"not JSON ({err})") from None
        if not isinstance(row, dict):
            raise LerobotFormatError(path, None, f"line {number}", f"expected a JSON object, got {line.strip()[:40]}")
        for key in keys:
            if key not in row:
                raise LerobotFormatError(path, None, f"line {number}", f"{key} missing")
        yield number, row


def _is_count(value) -> bool:
    """A non-negative integer (not a bool, not 1.0)."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _counts(table, key: str, path: Path, integers: bool = True) -> list:
    """The non-negative values of an episode-table column: integers below 2**63 (or any numbers), none null, NaN or
    infinite."""
    import pyarrow as pa

    column = table.column(key)
    if not (pa.types.is_integer(column.type) or (not integers and pa.types.is_floating(column.type))):
        kind = "integers" if integers else "numbers"
        raise LerobotFormatError(path, None, key, f"type {column.type}, expected {kind}")
    values = column.to_pylist()
    for row, value in enumerate(values):
        if value is None or not 0 <= value < (2**63 if integers else math.inf):  # 2**63: a uint64 past int64
            raise LerobotFormatError(
                path,
                None,
                key,
                f"row {row}: {_shown(value)}, expected a non-negative {'integer' if integers else 'number'}",
            )
    return values


def _shown(value) -> str:
    """A value as an error shows it: null for None and pandas' NA."""
    return "null" if value is None or type(value).__name__ == "NAType" else repr(value)


def _twice(index: int, before: str) -> str:
    return f"episode {index} is listed twice (also {before}): it would be prepared twice"


def check_root(root: str | Path, splits: Dict[str, Sequence[str]]) -> None:
    """One clear error unless ``root`` holds a LeRobot dataset for every suite ``splits`` names
    (``<root>/<suite>/meta/info.json``); ``splits`` maps a split's param to its suites."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(
            f"{root}: LeRobot root not found (data.lerobot_root: the folder holding one LeRobot "
            "dataset per suite, libero_90/, ...)"
        )
    present = [s for s in LIBERO_SUITES if (root / s / INFO).is_file()]
    if not present:
        raise InputError(
            f"{root}: no LeRobot dataset in it (expected <suite>/{INFO.as_posix()} for some of "
            f"{', '.join(LIBERO_SUITES)})"
        )
    for param, suites in splits.items():
        for suite in suites:
            if suite not in present:
                raise InputError(
                    f"{root}: suite {suite!r} of {param} has no LeRobot dataset (this root holds {', '.join(present)})"
                )
