"""What the keyframes stage produces: a :class:`Selection` of exactly K key frames per episode, and its file.

``data/keyframes/<split>.h5`` (one row per episode of ``data/prepared/<split>.h5``, same order)::

    indices   (E, K) int64     key-frame indices into the 81 prepared frames, sorted, first 0 and last 80
    gaps      (E, K-1) int64   index differences (frames from one key frame to the next)
    eps       (E,) float64     RDP threshold that keeps K frames (NaN for Uniform)
    exact     (E,) bool        RDP at eps keeps exactly these K (no tie was cut)
    attrs: k, selection (rdp | uniform), keyframe_ratio

Readers (training, rollout, evaluation) import only this module, so a change to the selection algorithm reruns
them only through the data it changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from kw.io import open_h5


@dataclass
class Selection:
    """Exactly-K key frames of a batch: ``indices (E, K) int64`` sorted; ``eps (E,)`` the largest threshold at
    which RDP keeps at least K frames (see :func:`select_rdp` for K = 2; NaN for Uniform); ``exact (E,) bool``
    True when RDP at ``eps`` keeps exactly these K frames (no tie had to be cut)."""

    indices: np.ndarray
    eps: np.ndarray
    exact: np.ndarray
    method: str = "rdp"  # "rdp" | "uniform" (the file's ``selection`` attribute)

    @property
    def gaps(self) -> np.ndarray:
        """``(E, K-1)`` frames between consecutive key frames (index differences)."""
        return np.diff(self.indices, axis=1)

    def known_gaps(self) -> np.ndarray | None:
        """``(K-1,)`` gaps fixed in advance, the same for every episode (Uniform: the rollout needs no gap
        estimator, paper section 4.4), or None where they depend on the episode (RDP)."""
        if self.method != "uniform":
            return None
        if not (self.indices == self.indices[:1]).all():
            raise ValueError("uniform key frames differ between episodes")
        return np.diff(self.indices[0])


def write_selection(path: str | Path, sel: Selection, k: int, selection: str, ratio: float) -> None:
    """Write one ``<split>.h5`` (see the module docstring)."""
    with h5py.File(path, "w") as f:
        f.attrs.update(dict(k=k, selection=selection, keyframe_ratio=ratio))
        f.create_dataset("indices", data=sel.indices.astype(np.int64))
        f.create_dataset("gaps", data=sel.gaps.astype(np.int64))
        f.create_dataset("eps", data=sel.eps.astype(np.float64))
        f.create_dataset("exact", data=sel.exact)


def read_keyframes(path: str | Path) -> Selection:
    """Read one ``<split>.h5`` written by :func:`write_selection`."""
    with open_h5(path, "key-frame selection", keys=("indices", "eps", "exact")) as f:
        return Selection(
            indices=f["indices"][()],
            eps=f["eps"][()],
            exact=f["exact"][()],
            method=str(f.attrs.get("selection", "rdp")),
        )
