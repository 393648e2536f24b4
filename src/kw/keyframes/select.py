"""The keyframes stage's logic: per-episode key frames of a prepared dataset, at an exact budget.

Reads the robot states of ``<prepared>/{train,eval}.h5`` (states only: ``(E, F, D)``, no images), builds the
state vector (``state_keys`` concatenated, each dimension z-scored with statistics of the *training* split so
units weigh comparably), and selects K frames per episode by RDP (``kw.keyframes.rdp``) or uniformly.

Output ``<out>/<split>.h5``::

    indices (E, K) int64   key frames, sorted, include 0 and F - 1
    gaps    (E, K-1) int64 differences of consecutive indices (what the gap estimator learns)
    eps     (E,) float64   RDP threshold found per episode (NaN for uniform)
    exact   (E,) bool      RDP at eps keeps exactly these frames (False where the tie-break cut a tie)
    attrs: k, selection, keyframe_ratio

and ``<out>/meta.json`` (params, normalisation statistics, per-split summaries).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from kw.config import as_dict
from kw.data.prepared_split import SPLITS, PreparedDataset
from kw.errors import InputError
from kw.faults import fault_point
from kw.io import atomic_path, write_json
from kw.keyframes.config import KeyframesConfig
from kw.keyframes.rdp import keyframe_count, select_rdp, select_uniform
from kw.keyframes.selection import Selection, write_selection

log = logging.getLogger(__name__)


STATE_CHUNK = 512  # episodes read and selected at a time: memory stays flat in the number of episodes


def _chunks(count: int) -> List[Tuple[int, int]]:
    return [(a, min(a + STATE_CHUNK, count)) for a in range(0, count, STATE_CHUNK)]


def split_normalisation(ds: PreparedDataset, keys) -> Tuple[np.ndarray, np.ndarray]:
    """:func:`normalisation` of a whole split, read :data:`STATE_CHUNK` episodes at a time (two passes: mean, then
    squared deviations); bit-identical to it when the split fits in one chunk."""
    if len(ds) <= STATE_CHUNK:
        return normalisation(ds.state_vectors(keys))

    def flat(a: int, b: int) -> np.ndarray:
        x = ds.state_vectors(keys, a, b)
        return x.reshape(-1, x.shape[-1])

    total, count = 0.0, 0
    for a, b in _chunks(len(ds)):
        x = flat(a, b)
        total, count = total + x.sum(axis=0), count + len(x)
    mean = total / count
    squares = sum(((flat(a, b) - mean) ** 2).sum(axis=0) for a, b in _chunks(len(ds)))
    std = np.sqrt(squares / count)
    return mean, np.where(std > 1e-12, std, 1.0)


def select_split(ds: PreparedDataset, keys, mean, std, k: int, selection: str) -> Selection:
    """:func:`select` over a split's normalised state vectors, :data:`STATE_CHUNK` episodes at a time (each
    episode's selection is independent of the others)."""
    parts = [select((ds.state_vectors(keys, a, b) - mean) / std, k, selection) for a, b in _chunks(len(ds))]
    return Selection(
        indices=np.concatenate([p.indices for p in parts]),
        eps=np.concatenate([p.eps for p in parts]),
        exact=np.concatenate([p.exact for p in parts]),
    )


def normalisation(train_states: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and standard deviation ``(D,)`` over all frames; constant dimensions get std 1."""
    flat = train_states.reshape(-1, train_states.shape[-1])
    std = flat.std(axis=0)
    return flat.mean(axis=0), np.where(std > 1e-12, std, 1.0)


def select(states: np.ndarray, k: int, selection: str) -> Selection:
    """Exactly ``k`` key frames for each of ``states (E, F, D)``."""
    if selection == "uniform":
        return select_uniform(states.shape[0], states.shape[1], k)
    return select_rdp(states, k)


def summary(sel: Selection) -> dict:
    gaps = sel.gaps
    finite = sel.eps[np.isfinite(sel.eps)]
    return {
        "episodes": int(len(sel.indices)),
        "mean_gap": float(gaps.mean()),
        "max_gap": int(gaps.max()),
        "min_gap": int(gaps.min()),
        "exact_fraction": float(sel.exact.mean()),
        "eps_median": float(np.median(finite)) if len(finite) else None,
    }


def build_keyframes(
    prepared_dir: str | Path, out_dir: str | Path, cfg: KeyframesConfig, ratio: float
) -> Dict[str, dict]:
    """Select key frames for every split of ``prepared_dir``; write ``out_dir`` atomically; return meta."""
    prepared_dir = Path(prepared_dir)
    paths = {split: prepared_dir / f"{split}.h5" for split in SPLITS if (prepared_dir / f"{split}.h5").exists()}
    if "train" not in paths:
        raise InputError(f"{prepared_dir}: no train.h5 (run the prepare stage first)")
    with PreparedDataset(paths["train"]) as ds:
        num_frames = ds.num_frames
        mean, std = split_normalisation(ds, cfg.state_keys) if cfg.normalise_states else (0.0, 1.0)
    try:
        k = keyframe_count(ratio, num_frames, cfg.frame_multiple)
    except ValueError as err:
        raise InputError(str(err)) from None
    meta = {
        "stage": "keyframes",
        "params": {**as_dict(cfg), "keyframe_ratio": ratio},
        "k": k,
        "num_frames": num_frames,
        "normalisation": {"mean": np.atleast_1d(mean).tolist(), "std": np.atleast_1d(std).tolist()},
        "splits": {},
    }
    with atomic_path(out_dir, is_dir=True) as tmp:
        for split, path in paths.items():
            with PreparedDataset(path) as ds:
                sel = select_split(ds, cfg.state_keys, mean, std, k, cfg.selection)
            write_selection(tmp / f"{split}.h5", sel, k, cfg.selection, ratio)
            fault_point("keyframes.split")
            meta["splits"][split] = summary(sel)
            log.info(
                "%s: %d episodes, K=%d, mean gap %.2f", split, len(sel.indices), k, meta["splits"][split]["mean_gap"]
            )
        write_json(tmp / "meta.json", meta)
    return meta
