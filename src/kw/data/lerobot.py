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
LeRobot's default, H.264 common). Step ``i``'s frame is the video frame at ``from_timestamp + timestamp[i]``.

Which columns become our episode fields is the documented, overridable mapping ``data.lerobot``
(:class:`kw.data.config.LerobotKeys`): LIBERO's camera names -> image features, our state names ->
``column`` or ``column[a:b]`` (a slice of a vector feature), and the action column. The instruction is the
step's task string (``task_index`` through the tasks table). Images are returned as stored: LeRobot's LIBERO
conversions are usually upright already, so set ``prepare.flip=none`` for them (LIBERO's own files are upside
down, hence the default ``rot180``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple

import cv2
import numpy as np

from kw.data.config import parse_column
from kw.data.libero import ACTION_DIM, LIBERO_SUITES, LiberoFormatError, RawEpisode
from kw.errors import InputError

VERSIONS = ("v2.0", "v2.1", "v3.0")
INFO = Path("meta") / "info.json"


class LerobotFormatError(LiberoFormatError):
    """A LeRobot dataset or episode that does not follow the layout: names the file, episode and key (handled by
    ``prepare`` as a LIBERO format error: fatal, or skipped with ``prepare.on_bad_episode=skip``)."""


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
        info_path = self.root / INFO
        if not info_path.is_file():
            raise LerobotFormatError(self.root, None, None, f"not a LeRobot dataset ({INFO} not found)")
        try:
            self.info = json.loads(info_path.read_text())
        except (OSError, ValueError) as err:
            raise LerobotFormatError(info_path, None, None, f"unreadable JSON ({err})") from None
        for key in ("codebase_version", "fps", "features", "data_path"):
            if key not in self.info:
                raise LerobotFormatError(info_path, None, key, "missing")
        self.version = str(self.info["codebase_version"])
        if self.version not in VERSIONS:
            raise LerobotFormatError(info_path, None, "codebase_version",
                                     f"{self.version!r} is not supported (expected one of {', '.join(VERSIONS)})")
        self.fps = float(self.info["fps"])
        self.features: Dict[str, dict] = self.info["features"]
        self.tasks = self._read_tasks()
        self.episodes = self._read_v3_episodes() if self.version == "v3.0" else self._read_v2_episodes()
        self._cached: tuple = (None, None, None)  # (data file, columns, table): the last one read

    # -- metadata -------------------------------------------------------------------------------------------------
    def _template(self, key: str, **fields) -> Path:
        template = self.info.get(key)
        if not template:
            raise LerobotFormatError(self.root / INFO, None, key, "missing (the dataset has video features)")
        return self.root / template.format(**fields)

    def _read_tasks(self) -> Dict[int, str]:
        if self.version == "v3.0":
            import pandas as pd

            path = self.root / "meta" / "tasks.parquet"
            table = _read_parquet_frame(path)
            if "task_index" not in table.columns:
                raise LerobotFormatError(path, None, "task_index", "missing")
            names = table["task"] if "task" in table.columns else pd.Series(table.index, index=table.index)
            return {int(i): str(t) for i, t in zip(table["task_index"], names)}
        path = self.root / "meta" / "tasks.jsonl"
        return {int(row["task_index"]): str(row["task"]) for row in _jsonl(path, ("task_index", "task"))}

    def _read_v2_episodes(self) -> List[EpisodeEntry]:
        chunk = int(self.info.get("chunks_size", 1000))
        entries = []
        for row in _jsonl(self.root / "meta" / "episodes.jsonl", ("episode_index", "length")):
            i = int(row["episode_index"])
            fields = {"episode_chunk": i // chunk, "episode_index": i}
            videos = {k: (self._template("video_path", video_key=k, **fields), 0.0) for k in self.video_keys}
            entries.append(EpisodeEntry(i, int(row["length"]), self._template("data_path", **fields), None, videos))
        return sorted(entries, key=lambda e: e.index)

    def _read_v3_episodes(self) -> List[EpisodeEntry]:
        folder = self.root / "meta" / "episodes"
        files = sorted(folder.glob("chunk-*/file-*.parquet"))
        if not files:
            raise LerobotFormatError(folder, None, None, "no chunk-*/file-*.parquet episode tables")
        entries = []
        for path in files:
            table = _read_parquet_frame(path)
            needed = ["episode_index", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                      "dataset_to_index"]
            needed += [f"videos/{k}/{f}" for k in self.video_keys for f in ("chunk_index", "file_index",
                                                                             "from_timestamp")]
            for key in needed:
                if key not in table.columns:
                    raise LerobotFormatError(path, None, key, "missing")
            for row in table.to_dict("records"):
                data = self._template("data_path", chunk_index=int(row["data/chunk_index"]),
                                      file_index=int(row["data/file_index"]))
                videos = {k: (self._template("video_path", video_key=k, chunk_index=int(row[f"videos/{k}/chunk_index"]),
                                             file_index=int(row[f"videos/{k}/file_index"])),
                              float(row[f"videos/{k}/from_timestamp"])) for k in self.video_keys}
                entries.append(EpisodeEntry(int(row["episode_index"]), int(row["length"]), data,
                                            (int(row["dataset_from_index"]), int(row["dataset_to_index"])), videos))
        return sorted(entries, key=lambda e: e.index)

    def state_widths(self, states: Mapping[str, str]) -> Dict[str, int]:
        """Our state name -> its width, from the features' shapes and the mapping's slices (``data.lerobot.states``)."""
        widths = {}
        for name, spec in states.items():
            column, part = parse_column(spec)
            if column not in self.features:
                raise LerobotFormatError(self.root / INFO, None, column,
                                         f"no such feature (data.lerobot.states.{name}; the dataset has "
                                         f"{', '.join(self.features)})")
            width = int(np.prod(self.features[column].get("shape", [1])))
            widths[name] = len(range(width)[part]) if part is not None else width
        return widths

    @property
    def video_keys(self) -> List[str]:
        return [k for k, f in self.features.items() if f.get("dtype") == "video"]

    # -- one episode ------------------------------------------------------------------------------------------------
    def read_episode(self, entry: EpisodeEntry, suite: str, cameras: Mapping[str, str], camera: str,
                     states: Mapping[str, str], action: str,
                     select_frames: Optional[Callable[[np.ndarray], np.ndarray]] = None) -> RawEpisode:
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
            raise LerobotFormatError(self.root / INFO, None, image,
                                     f"no such feature (data.lerobot.cameras.{camera}; the dataset has "
                                     f"{', '.join(self.features)})")
        columns = [action, "task_index", "timestamp", *(parse_column(spec)[0] for spec in states.values())]
        if self.features[image].get("dtype") != "video":
            columns.append(image)
        table = self._rows(entry, demo, columns)
        actions = _vectors(table, action, None, where, demo)
        if len(actions) == 0:
            raise LerobotFormatError(where, demo, action, "empty episode (0 steps)")
        if actions.shape[1] != ACTION_DIM:
            raise LerobotFormatError(where, demo, action, f"width {actions.shape[1]}, expected {ACTION_DIM}")
        state_arrays = {}
        for name, spec in states.items():
            column, part = parse_column(spec)
            state_arrays[name] = _vectors(table, column, part, where, demo)
        task = _column(table, "task_index", where, demo)[0].as_py()
        if task not in self.tasks:
            raise LerobotFormatError(where, demo, "task_index", f"{task} is not in the tasks table")
        rows = np.arange(len(actions)) if select_frames is None else np.asarray(select_frames(actions), np.int64)
        if self.features[image].get("dtype") == "video":
            times = _vectors(table, "timestamp", None, where, demo)[:, 0]
            path, start = entry.videos[image]
            frames = decode_video_frames(path, start + times[rows], self.fps, demo, image)
        else:
            frames = _decode_images(_column(table, image, where, demo), rows, where, demo, image)
        instruction = self.tasks[task]
        return RawEpisode(source=str(self.root / f"episode_{entry.index:06d}"), demo=demo, suite=suite,
                          task=re.sub(r"[^0-9a-z]+", "_", instruction.lower()).strip("_"), instruction=instruction,
                          actions=actions, frames=frames, states=state_arrays, frame_steps=rows)

    def _rows(self, entry: EpisodeEntry, demo: str, columns: Sequence[str]):
        """The episode's rows of ``columns`` (those present: a missing one is reported by its reader). A v3 file holds
        many episodes, read in order: the last file read is kept, so each is read once."""
        import pyarrow.compute as pc

        wanted = tuple(dict.fromkeys([*columns, "index"]))
        if self._cached[:2] != (entry.data_file, wanted):
            schema = _read_parquet_schema(entry.data_file, demo)
            present = [c for c in wanted if c in schema.names]
            self._cached = (entry.data_file, wanted, _read_parquet_table(entry.data_file, demo, present))
        table = self._cached[2]
        if entry.rows is not None:
            index = _column(table, "index", entry.data_file, demo)
            mask = pc.and_(pc.greater_equal(index, entry.rows[0]), pc.less(index, entry.rows[1]))
            table = table.filter(mask)
        if table.num_rows != entry.length:
            raise LerobotFormatError(entry.data_file, demo, None,
                                     f"{table.num_rows} rows, but the episode table says {entry.length} steps")
        return table


def decode_video_frames(path: Path, times: np.ndarray, fps: float, demo: str, key: str) -> np.ndarray:
    """Frames of the mp4 at ``path`` at ``times`` (s, sorted) -> ``(len(times), H, W, 3) uint8`` RGB.

    Decodes forward from the keyframe before the first time and takes, for each time, the frame whose
    presentation time is within half a frame period of it (PyAV; any codec its FFmpeg decodes, AV1 included)."""
    import av

    if not path.is_file():
        raise LerobotFormatError(path, demo, key, "video file not found")
    tolerance = 0.5 / fps
    out: List[Optional[np.ndarray]] = [None] * len(times)
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            if len(times):
                container.seek(max(int(float(times[0] - tolerance) / stream.time_base), 0), stream=stream,
                               backward=True, any_frame=False)
            want = 0
            for frame in container.decode(stream):
                if want == len(times):
                    break
                t = float(frame.pts * stream.time_base)
                while want < len(times) and t > times[want] + tolerance:
                    want += 1  # a time no frame matched: reported below
                if want < len(times) and abs(t - times[want]) <= tolerance:
                    image = frame.to_ndarray(format="rgb24")
                    while want < len(times) and abs(t - times[want]) <= tolerance:
                        out[want] = image
                        want += 1
    except av.FFmpegError as err:
        raise LerobotFormatError(path, demo, key, f"undecodable video ({err})") from None
    missing = [i for i, f in enumerate(out) if f is None]
    if missing:
        raise LerobotFormatError(path, demo, key, f"no frame at {float(times[missing[0]]):.4f} s "
                                 f"({len(missing)} of {len(times)} requested frames missing)")
    return np.stack(out)


def _decode_images(column, rows: np.ndarray, path: Path, demo: str, key: str) -> np.ndarray:
    frames = []
    for i in rows:
        value = column[int(i)].as_py()
        data = value.get("bytes") if isinstance(value, dict) else value
        if not data:
            raise LerobotFormatError(path, demo, key, f"step {int(i)}: no image bytes (images stored by path are "
                                     "not supported)")
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise LerobotFormatError(path, demo, key, f"step {int(i)}: undecodable image bytes")
        frames.append(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
    if len({f.shape for f in frames}) > 1:
        raise LerobotFormatError(path, demo, key, "images of different sizes in one episode")
    return np.stack(frames) if frames else np.zeros((0, 0, 0, 3), np.uint8)


def _vectors(table, column: str, part: Optional[slice], path: Path, demo: str) -> np.ndarray:
    """``(T, D) float64`` from a scalar or fixed-width list column, sliced by ``part``; non-finite is an error."""
    import pyarrow as pa

    values = _column(table, column, path, demo).combine_chunks()
    if pa.types.is_list(values.type) or pa.types.is_fixed_size_list(values.type) \
            or pa.types.is_large_list(values.type):
        lengths = set(values.value_lengths().to_pylist()) if not pa.types.is_fixed_size_list(values.type) else \
            {values.type.list_size}
        if len(lengths) > 1:
            raise LerobotFormatError(path, demo, column, f"rows of different widths {sorted(lengths)}")
        width = lengths.pop() if lengths else 0
        data = np.asarray(values.flatten().to_numpy(zero_copy_only=False), np.float64).reshape(len(values), width)
    elif pa.types.is_floating(values.type) or pa.types.is_integer(values.type):
        data = np.asarray(values.to_numpy(zero_copy_only=False), np.float64)[:, None]
    else:
        raise LerobotFormatError(path, demo, column, f"type {values.type}, expected numbers or a list of numbers")
    if part is not None:
        if (part.stop or 0) > data.shape[1]:
            raise LerobotFormatError(path, demo, column, f"slice [{part.start or ''}:{part.stop or ''}] is past its "
                                     f"width {data.shape[1]} (data.lerobot.states)")
        data = data[:, part]
    bad = ~np.isfinite(data)
    if bad.any():
        raise LerobotFormatError(path, demo, column, f"non-finite value {data[bad][0]} at step "
                                 f"{int(np.argwhere(bad)[0][0])}")
    return data


def _column(table, name: str, path: Path, demo: str):
    if name not in table.column_names:
        raise LerobotFormatError(path, demo, name, "missing column")
    return table.column(name)


def _read_parquet_table(path: Path, demo: Optional[str], columns: Optional[Sequence[str]] = None):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise LerobotFormatError(path, demo, None, "parquet file not found")
    try:
        return pq.read_table(path, columns=None if columns is None else list(columns))
    except (OSError, pa.ArrowException) as err:
        raise LerobotFormatError(path, demo, None, f"not a readable parquet file ({err})") from None


def _read_parquet_schema(path: Path, demo: Optional[str]):
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise LerobotFormatError(path, demo, None, "parquet file not found")
    try:
        return pq.read_schema(path)
    except (OSError, pa.ArrowException) as err:
        raise LerobotFormatError(path, demo, None, f"not a readable parquet file ({err})") from None


def _read_parquet_frame(path: Path):
    return _read_parquet_table(path, None).to_pandas()


def _jsonl(path: Path, keys: Sequence[str]) -> Iterator[dict]:
    if not path.is_file():
        raise LerobotFormatError(path, None, None, "not found")
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError as err:
            raise LerobotFormatError(path, None, f"line {number}", f"not JSON ({err})") from None
        for key in keys:
            if key not in row:
                raise LerobotFormatError(path, None, f"line {number}", f"{key} missing")
        yield row


def check_root(root: str | Path, splits: Dict[str, Sequence[str]]) -> None:
    """One clear error unless ``root`` holds a LeRobot dataset for every suite ``splits`` names
    (``<root>/<suite>/meta/info.json``); ``splits`` maps a split's param to its suites."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: LeRobot root not found (data.lerobot_root: the folder holding one LeRobot "
                         "dataset per suite, libero_90/, ...)")
    present = [s for s in LIBERO_SUITES if (root / s / INFO).is_file()]
    if not present:
        raise InputError(f"{root}: no LeRobot dataset in it (expected <suite>/{INFO.as_posix()} for some of "
                         f"{', '.join(LIBERO_SUITES)})")
    for param, suites in splits.items():
        for suite in suites:
            if suite not in present:
                raise InputError(f"{root}: suite {suite!r} of {param} has no LeRobot dataset (this root holds "
                                 f"{', '.join(present)})")

