"""Reference rows that need no generator: what memorising the training set scores.

- ``retrieval``: the nearest training episode. First by instruction: the training instructions whose embedding
  (the text encoder's token states, mean-pooled, unit length) is most similar to the query's (cosine; a seen task
  finds its own instruction); then, among their episodes, the first frame nearest to the query's (mean squared
  difference of 32x32 thumbnails). Its video is that episode's own key frames at its own key-frame positions, the
  frames between them filled by FILM.
- ``task_mean``: where the query's task is a training task (a seen task: the same task file, so the same scene
  layout and instruction; an instruction alone recurs across layouts), the per-pixel mean of the key frames of that
  task's training episodes, at the mean of their key-frame positions (rounded as the gap estimator's gaps are,
  ``kw.gaps.model.normalise_gaps``), filled by FILM. Not defined for unseen tasks.

A world model that does not beat these on seen tasks has learned less than a lookup table. Conventions: frames
``(..., H, W, 3) uint8`` upright; key-frame positions ``(K,) int64`` frame indices from 0 to F - 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import cv2
import numpy as np

from kw.data.prepared_split import PreparedDataset
from kw.gaps.model import normalise_gaps

THUMBNAIL = 32  # side of the first-frame thumbnails compared by retrieval (full frames at paper size: 3 MB each)
SAME_TEXT = 1e-6  # cosine similarities this close to the best count as the same instruction


def thumbnail(frame: np.ndarray) -> np.ndarray:
    """``(H, W, 3) uint8`` -> ``(THUMBNAIL, THUMBNAIL, 3) float32`` in [0, 1] (area-averaged)."""
    return cv2.resize(frame, (THUMBNAIL, THUMBNAIL), interpolation=cv2.INTER_AREA).astype(np.float32) / 255


def pooled(token_states: np.ndarray) -> np.ndarray:
    """``(N, L, D)`` token states -> ``(N, D)`` unit-length mean-pooled embeddings."""
    mean = np.asarray(token_states, np.float64).mean(axis=1)
    return mean / np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-12)


def nearest_episode(
    query_text: np.ndarray, query_first: np.ndarray, train_text: np.ndarray, train_first: np.ndarray
) -> int:
    """Index of the nearest training episode: ``query_text (D,)`` and ``train_text (N, D)`` unit embeddings,
    ``query_first (h, w, 3)`` and ``train_first (N, h, w, 3)`` thumbnails. Instruction first, then first frame;
    ties go to the earlier episode."""
    similarity = train_text @ query_text
    candidates = np.flatnonzero(similarity >= similarity.max() - SAME_TEXT)
    distance = ((train_first[candidates] - query_first) ** 2).mean(axis=(1, 2, 3))
    return int(candidates[np.argmin(distance)])


def mean_positions(positions: np.ndarray, frames: int) -> np.ndarray:
    """Mean key-frame positions of ``positions (M, K)`` episodes as valid positions ``(K,) int64`` (0 first,
    ``frames - 1`` last, strictly increasing)."""
    gaps = normalise_gaps(np.diff(np.asarray(positions, np.float64), axis=1).mean(axis=0), frames - 1)
    return np.concatenate([[0], np.cumsum(gaps)]).astype(np.int64)


@dataclass
class Reference:
    """One reference row's key frames ``(K, H, W, 3) uint8`` and their positions ``(K,) int64``."""

    keyframes: np.ndarray
    positions: np.ndarray


class TrainingMemory:
    """The training split seen as a lookup table: per episode its instruction, task, first-frame thumbnail and
    key-frame positions (``train_keys (N, K)``); key frames are read from ``prepared`` when asked for."""

    def __init__(self, prepared: PreparedDataset, train_keys: np.ndarray, embed):
        """``embed(list of str) -> (n, L, D)`` token states (the generator's text encoder)."""
        self.ds, self.keys = prepared, np.asarray(train_keys)
        self.instructions: List[str] = list(prepared.column("instruction"))
        self.tasks: List[str] = list(prepared.column("task"))
        self.prompts = sorted(set(self.instructions))
        text = pooled(np.asarray(embed(self.prompts)))
        self.text = text[[self.prompts.index(s) for s in self.instructions]]
        self.first = np.stack([thumbnail(prepared.frames(i)[0]) for i in range(len(prepared))])
        self.embed = embed
        self._means: Dict[str, Reference] = {}

    def retrieval(self, instruction: str, first: np.ndarray) -> Tuple[int, Reference]:
        """The nearest training episode's index and its key frames, for a query instruction and first frame."""
        query = pooled(np.asarray(self.embed([instruction])))[0]
        j = nearest_episode(query, thumbnail(first), self.text, self.first)
        return j, Reference(self.ds.frames(j)[self.keys[j]], self.keys[j].astype(np.int64))

    def task_mean(self, task: str, frames: int) -> Optional[Reference]:
        """The mean key frames of the training episodes of this task (the prepared ``task`` field: its task
        file), or None (an unseen task)."""
        if task not in self._means:
            episodes = [i for i, s in enumerate(self.tasks) if s == task]
            if not episodes:
                return None
            total = sum(self.ds.frames(i)[self.keys[i]].astype(np.float64) for i in episodes)
            mean = np.round(total / len(episodes)).clip(0, 255).astype(np.uint8)
            self._means[task] = Reference(mean, mean_positions(self.keys[episodes], frames))
        return self._means[task]
