"""The prepared dataset: one HDF5 file per split holding fixed-length episodes.

Layout of ``<split>.h5`` (N episodes of F frames, upright images)::

    frames          (N, F, H, W, 3) uint8   gzip chunks of (1, C, H, W, 3): C frames of one episode, as many as
                                            fit in CHUNK_BYTES (the whole episode at 64x64, one frame at
                                            768x1360, so a training pair does not decompress an episode)
    states/<name>   (N, F, D) float64       robot states sampled at the frames' instants (ee_pos, joint_states, ...)
    steps           (N, F) int64            index of each frame in the raw demo (before no-op removal)
    instruction, suite, task, source, demo   (N,) UTF-8 strings; source is relative to the raw data root
    raw_steps, kept_steps                    (N,) int64: demo length before / after no-op removal
    attrs: fps, frames, height, width, format_version

Episodes are appended one at a time and read one at a time, so neither side holds a split in memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, Mapping

import h5py
import numpy as np

from kw.errors import InputError
from kw.io import create_h5, open_h5

FORMAT_VERSION = 1
SPLITS = ("train", "eval")  # file stems: <split>.h5
# Suffix of the seen-task suite in eval.h5: demos of a training suite's tasks held out of training
# (prepare.heldin_demos), scored apart from the held-out suites (tasks the model has seen, in new arrangements).
HELDIN_SUFFIX = "_heldin"
# Suffix of the validation split in eval.h5: the next demos of each training task (prepare.validation_demos), on
# which designs are chosen; never one of the suites a result is reported on.
VALIDATION_SUFFIX = "_val"


def is_heldin(suite: str) -> bool:
    """Whether ``suite`` (an eval.h5 suite name) holds seen tasks (``<training suite>_heldin``)."""
    return suite.endswith(HELDIN_SUFFIX)


def is_validation(suite: str) -> bool:
    """Whether ``suite`` (an eval.h5 suite name) is the validation split (``<training suite>_val``)."""
    return suite.endswith(VALIDATION_SUFFIX)


def is_seen_goal(suite: str) -> bool:
    """Whether ``suite`` holds training goals (the seen-task suite or the validation split): never part of the
    held-out suites' means."""
    return is_heldin(suite) or is_validation(suite)


STRING_FIELDS = ("instruction", "suite", "task", "source", "demo")
INT_FIELDS = ("raw_steps", "kept_steps")
_STR = h5py.string_dtype("utf-8")
BLOCK = 64  # episodes per chunk of the per-episode fields (states, steps, strings)
CHUNK_BYTES = 1 << 20  # target size of one frames chunk (uncompressed)


def frames_per_chunk(frames: int, height: int, width: int) -> int:
    """Frames of one episode in one chunk: as many as fit in :data:`CHUNK_BYTES`, at least 1, at most ``frames``."""
    return int(min(frames, max(1, CHUNK_BYTES // (height * width * 3))))


@dataclass
class PreparedEpisode:
    frames: np.ndarray  # (F, H, W, 3) uint8, upright
    states: Dict[str, np.ndarray]  # name -> (F, D) float64
    steps: np.ndarray  # (F,) int64 raw step index of each frame
    instruction: str
    suite: str
    task: str
    source: str
    demo: str
    raw_steps: int
    kept_steps: int


class PreparedWriter:
    """Append :class:`PreparedEpisode` s to a new split file. Use as a context manager."""

    def __init__(
        self,
        path: str | Path,
        frames: int,
        height: int,
        width: int,
        state_dims: Mapping[str, int],
        fps: int,
        compression: int = 4,
    ):
        self.path = Path(path)
        # track_times=False everywhere (h5py's default) keeps the bytes a function of the content alone.
        self._f = create_h5(self.path)  # small caches: memory flat in the number of episodes
        self._f.attrs.update(dict(fps=fps, frames=frames, height=height, width=width, format_version=FORMAT_VERSION))
        gz = dict(compression="gzip", compression_opts=compression) if compression else {}
        self._frames = self._f.create_dataset(
            "frames",
            (0, frames, height, width, 3),
            np.uint8,
            maxshape=(None, frames, height, width, 3),
            chunks=(1, frames_per_chunk(frames, height, width), height, width, 3),
            **gz,
        )
        self._states = {
            n: self._f.create_dataset(
                f"states/{n}", (0, frames, d), np.float64, maxshape=(None, frames, d), chunks=(BLOCK, frames, d), **gz
            )
            for n, d in state_dims.items()
        }
        self._steps = self._f.create_dataset(
            "steps", (0, frames), np.int64, maxshape=(None, frames), chunks=(256, frames)
        )
        self._scalars = {
            n: self._f.create_dataset(n, (0,), _STR, maxshape=(None,), chunks=(1024,)) for n in STRING_FIELDS
        }
        self._scalars.update(
            {n: self._f.create_dataset(n, (0,), np.int64, maxshape=(None,), chunks=(1024,)) for n in INT_FIELDS}
        )
        self.count = 0
        self._pending: list = []  # episodes whose small fields are not written yet

    def append(self, ep: PreparedEpisode) -> None:
        """Write the episode's frames now (their own chunk); its small per-episode fields go out in blocks of
        :data:`BLOCK` episodes, one whole chunk at a time: rewriting a half-filled compressed chunk on every append
        fragments the file and made HDF5's bookkeeping grow with the episode count."""
        i = self.count
        self._frames.resize(i + 1, axis=0)
        self._frames[i] = ep.frames
        self._pending.append(ep)
        self.count += 1
        if len(self._pending) == BLOCK:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        start, eps = self.count - len(self._pending), self._pending
        stop = start + len(eps)
        for ds in [self._steps, *self._states.values(), *self._scalars.values()]:
            ds.resize(stop, axis=0)
        self._steps[start:stop] = np.stack([ep.steps for ep in eps])
        for n, ds in self._states.items():
            ds[start:stop] = np.stack([ep.states[n] for ep in eps])
        for n in STRING_FIELDS + INT_FIELDS:
            self._scalars[n][start:stop] = [getattr(ep, n) for ep in eps]
        self._pending = []

    def close(self) -> None:
        if self._f.id.valid:
            self._flush()
            self._f.close()

    def __enter__(self) -> "PreparedWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class PreparedDataset:
    """Read-only view of a split file; episodes load lazily, one at a time."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._f = open_h5(
            self.path,
            "prepared split",
            keys=("frames", "states", "steps", *STRING_FIELDS, *INT_FIELDS),
            attrs=("fps", "frames"),
        )
        self.fps = int(self._f.attrs["fps"])
        self.num_frames = int(self._f.attrs["frames"])
        self.state_names = sorted(self._f["states"].keys())

    def __len__(self) -> int:
        return int(self._f["frames"].shape[0])

    @property
    def frame_shape(self) -> tuple:
        """``(F, H, W, 3)``: the shape of one episode's frames."""
        return tuple(self._f["frames"].shape[1:])

    def frames(self, episode: int) -> np.ndarray:
        """``(F, H, W, 3) uint8`` frames of one episode (no states or strings read)."""
        return self._f["frames"][episode]

    @property
    def whole_episode_chunks(self) -> bool:
        """Whether one chunk holds a whole episode (then reading it whole costs the same as reading one frame)."""
        chunks = self._f["frames"].chunks
        return chunks is None or chunks[1] >= self.num_frames

    def frames_at(self, episode: int, indices) -> np.ndarray:
        """``(len(indices), H, W, 3) uint8``: the frames ``indices`` of one episode, reading only their chunks
        (one read per frame: h5py's point selection is far slower)."""
        data = self._f["frames"]
        return (
            np.stack([data[episode, int(i)] for i in indices])
            if len(indices)
            else np.zeros((0, *data.shape[2:]), np.uint8)
        )

    def states(self, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Episodes ``[start, stop)``' ``(E, F, D)`` array of one state (default: all; no images)."""
        return self._f["states"][name][start:stop]

    def state_vectors(self, keys, start: int = 0, stop: int | None = None) -> np.ndarray:
        """``(E, F, D)`` float64: the named states of episodes ``[start, stop)`` (default all), concatenated along
        the last axis in the order of ``keys``."""
        missing = [k for k in keys if k not in self.state_names]
        if missing:
            raise InputError(
                f"{self.path}: keyframes.state_keys {missing} not in the prepared states {self.state_names}"
            )
        return np.concatenate([self.states(k, start, stop) for k in keys], axis=2)

    def column(self, name: str) -> list:
        """A per-episode scalar field for all episodes (strings decoded)."""
        data = self._f[name][()]
        return [x.decode("utf-8") for x in data] if name in STRING_FIELDS else data.tolist()

    def __getitem__(self, i: int) -> PreparedEpisode:
        f = self._f
        return PreparedEpisode(
            frames=f["frames"][i],
            states={n: f["states"][n][i] for n in self.state_names},
            steps=f["steps"][i],
            **{n: f[n][i].decode("utf-8") for n in STRING_FIELDS},
            **{n: int(f[n][i]) for n in INT_FIELDS},
        )

    def __iter__(self) -> Iterator[PreparedEpisode]:
        for i in range(len(self)):
            yield self[i]

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> "PreparedDataset":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
