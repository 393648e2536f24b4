"""Rollout results on disk, batch by batch: each process appends to its own part file, the main one merges.

A part (and the merged ``rollout.h5``) is an HDF5 file with one dataset per array of a rollout batch, episodes on
axis 0: videos ``(N, F, H, W, 3) uint8`` (gzip, one chunk per episode), gaps ``(N, K-1) int64``, times ``(N,)``
float64 seconds, ``episode (N,) int64`` (indices into ``eval.h5``). Appending grows every dataset along axis 0, so
a process never holds more than one batch of videos, whatever the number of episodes; the merge copies one episode
at a time in ``episode`` order, so the merged file does not depend on how episodes were split across processes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, Sequence

import numpy as np


def _is_video(value: np.ndarray) -> bool:
    return value.dtype == np.uint8 and value.ndim == 5


def _create(f, key: str, value: np.ndarray, rows: int, resizable: bool):
    """An empty dataset shaped like ``value`` with ``rows`` episodes (resizable along axis 0 if asked)."""
    extra = dict(compression="gzip", compression_opts=4, chunks=(1, *value.shape[1:])) if _is_video(value) else {}
    if resizable:
        extra["maxshape"] = (None, *value.shape[1:])
    return f.create_dataset(key, shape=(rows, *value.shape[1:]), dtype=value.dtype, **extra)


class PartWriter:
    """Appends rollout batches (``{key: array with episodes on axis 0}``, the same keys every time) to ``path``."""

    def __init__(self, path: str | Path):
        import h5py

        self.file = h5py.File(path, "w")
        self.rows = 0

    def append(self, batch: Dict[str, np.ndarray]) -> None:
        n = {len(v) for v in batch.values()}
        if len(n) != 1:
            raise ValueError(f"rollout batch: arrays disagree on the episode count {sorted(n)}")
        n = n.pop()
        for key, value in batch.items():
            if key not in self.file:
                _create(self.file, key, value, 0, resizable=True)
            self.file[key].resize(self.rows + n, axis=0)
            self.file[key][self.rows :] = value
        self.rows += n

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> "PartWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def merge_parts(parts: Sequence[str | Path], out: str | Path) -> int:
    """Merge part files into ``out``, episodes sorted by ``episode``; returns the episode count."""
    import h5py

    opened = [h5py.File(p, "r") for p in parts]
    try:
        files = [f for f in opened if "episode" in f and len(f["episode"])]  # a process may have had no episodes
        if not files:
            raise ValueError(f"no rolled-out episodes in {[str(p) for p in parts]}")
        keys = list(files[0].keys())
        where = sorted((int(e), i, row) for i, f in enumerate(files) for row, e in enumerate(f["episode"][()]))
        with h5py.File(out, "w") as merged:
            for key in keys:
                first = files[0][key]
                dset = _create(merged, key, first[:1], len(where), resizable=False)
                if _is_video(first[:1]):
                    for row, (_, i, src) in enumerate(where):  # one episode in memory at a time
                        dset[row] = files[i][key][src]
                else:
                    small = [f[key][()] for f in files]
                    dset[:] = np.stack([small[i][src] for _, i, src in where])
        return len(where)
    finally:
        for f in opened:
            f.close()
