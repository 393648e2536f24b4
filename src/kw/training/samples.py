"""Training samples for the learned parts, read from a prepared split and its key frames.

Conventions: frames come from ``data/prepared/<split>.h5`` (upright, ``(F, H, W, 3) uint8``) and key-frame
indices from ``data/keyframes/<split>.h5`` (``(N, K)`` sorted frame indices, first 0, last F-1). Images become
``(3, H, W) float32`` in [-1, 1] (:func:`to_model`). Samples are dicts of arrays, as ``kw.training.loop.fit`` expects;
any randomness inside a sample (the in-between frame of a FILM triplet) uses torch's generator, which the loop
seeds per sample (``kw.training.batches``), so samples are reproducible and resumable, in any worker process.

Frames are read lazily. Where the prepared file holds a whole episode per chunk (small frames), whole episodes
are read and cached (512 MiB by default); otherwise (a chunk of a few frames at 128x128 or 144x256, one frame at
768x1360) only the frames a sample needs are read, one by one, uncached. Memory stays bounded by the cache, not by
the split.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import Dict

import numpy as np
import torch

from kw.data.prepared_split import PreparedDataset
from kw.errors import InputError
from kw.keyframes.selection import read_keyframes
from kw.visual.tensors import to_model


class EpisodeReader:
    """Lazy, cached access to the frames of a prepared split."""

    def __init__(self, prepared_file: str | Path, cache_bytes: int = 1 << 29):
        self.path = Path(prepared_file)
        self._ds = None
        self._cache: "OrderedDict[int, np.ndarray]" = OrderedDict()
        with PreparedDataset(self.path) as ds:
            self.instructions = ds.column("instruction")
            self.num_episodes = len(ds)
            self.num_frames = ds.num_frames
            episode_bytes = int(np.prod(ds.frame_shape))
        # a tiny split fits whole (no re-reading); a full-resolution one keeps a couple of episodes
        self._size = max(2, cache_bytes // max(1, episode_bytes))

    def frames_at(self, episode: int, indices) -> np.ndarray:
        """``(len(indices), H, W, 3) uint8``: some frames of one episode (see the module docstring for caching)."""
        if self._ds is None:
            self._ds = PreparedDataset(self.path)
        if self._ds.whole_episode_chunks:
            return self.frames(episode)[np.asarray(indices, dtype=np.int64)]
        return self._ds.frames_at(episode, indices)

    def frames(self, episode: int) -> np.ndarray:
        """``(F, H, W, 3) uint8`` of one episode."""
        if episode in self._cache:
            self._cache.move_to_end(episode)
            return self._cache[episode]
        if self._ds is None:
            self._ds = PreparedDataset(self.path)
        frames = self._ds.frames(episode)
        self._cache[episode] = frames
        if len(self._cache) > self._size:
            self._cache.popitem(last=False)
        return frames

    def __getstate__(self):  # an open HDF5 handle does not cross process boundaries
        state = dict(self.__dict__)
        state["_ds"], state["_cache"] = None, OrderedDict()
        return state


class KeyframeClips:
    """The key-frame clips of a split, read on access: ``clips[i]`` -> ``(K, H, W, 3) uint8`` of episode ``i``.
    Holds only the key-frame indices and the reader's minimal episode cache (2 episodes: each clip is read once,
    in order, so a larger cache would only grow with the split)."""

    def __init__(self, prepared_file: str | Path, keyframes_file: str | Path, cache_bytes: int = 0):
        self.reader = EpisodeReader(prepared_file, cache_bytes)
        self.indices = read_keyframes(keyframes_file).indices  # (N, K)
        self.instructions = self.reader.instructions
        if len(self.indices) != self.reader.num_episodes:
            raise InputError(
                f"{keyframes_file}: {len(self.indices)} episodes, {prepared_file}: "
                f"{self.reader.num_episodes} (rerun the keyframes stage)"
            )

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> np.ndarray:
        return self.reader.frames_at(int(i), self.indices[i])


class MirroredClips:
    """``clips`` (a :class:`KeyframeClips`) followed by every clip mirrored left-right: ``2 N`` clips, ``clips[N + i]``
    the clip ``i`` with its width axis reversed, under the same instruction. A mirror keeps what an instruction
    says unless it names a side (:func:`sided_instructions`)."""

    def __init__(self, clips):
        self.clips = clips
        self.instructions = list(clips.instructions) * 2

    def __len__(self) -> int:
        return 2 * len(self.clips)

    def __getitem__(self, i: int) -> np.ndarray:
        n = len(self.clips)
        clip = self.clips[int(i) % n]
        return np.ascontiguousarray(clip[:, :, ::-1]) if i >= n else clip


SIDES = ("left", "right")


def sided_instructions(instructions) -> list:
    """The instructions that name a side (a word beginning ``left`` or ``right``: ``leftmost`` too), which a mirror
    would make false."""
    return sorted({s for s in instructions if any(w.strip(".,;:'\"").startswith(SIDES) for w in s.lower().split())})


def mirrored(clips, where: str, key: str) -> MirroredClips:
    """:class:`MirroredClips` of ``clips``, or an :class:`InputError` naming ``where`` (the file) and ``key`` (the
    param) when an instruction names a side."""
    sided = sided_instructions(clips.instructions)
    if sided:
        raise InputError(
            f"{where}: {key}: instruction {sided[0]!r} names a side, which a mirror would swap (set it to false)"
        )
    return MirroredClips(clips)


class GapPairs(torch.utils.data.Dataset):
    """Every consecutive key-frame pair ``(i, j)`` of every episode: ``first``, ``second`` images, ``gap = j - i``."""

    def __init__(self, prepared_file: str | Path, keyframes_file: str | Path):
        self.reader = EpisodeReader(prepared_file)
        self.indices = read_keyframes(keyframes_file).indices  # (N, K)
        n, k = self.indices.shape
        self.pairs = np.stack(np.meshgrid(np.arange(n), np.arange(k - 1), indexing="ij"), -1).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, item: int) -> Dict[str, torch.Tensor]:
        episode, p = self.pairs[item]
        i, j = self.indices[episode, p], self.indices[episode, p + 1]
        first, second = self.reader.frames_at(int(episode), [i, j])
        return {"first": to_model(first), "second": to_model(second), "gap": torch.tensor(float(j - i))}


class InterpolationTriplets(torch.utils.data.Dataset):
    """Key-frame pairs with at least one frame between them, plus one true in-between frame drawn uniformly:
    ``first``, ``second``, ``middle`` images and its time ``t = (m - i) / (j - i)`` in (0, 1). Empty when every
    frame is a key frame."""

    def __init__(self, prepared_file: str | Path, keyframes_file: str | Path):
        self.reader = EpisodeReader(prepared_file)
        self.indices = read_keyframes(keyframes_file).indices
        gaps = np.diff(self.indices, axis=1)
        self.pairs = np.argwhere(gaps >= 2)  # (episode, pair); none at keyframe_ratio=1.0

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, item: int) -> Dict[str, torch.Tensor]:
        episode, p = self.pairs[item]
        i, j = int(self.indices[episode, p]), int(self.indices[episode, p + 1])
        m = int(torch.randint(i + 1, j, ()).item())
        first, middle, second = self.reader.frames_at(int(episode), [i, m, j])
        return {
            "first": to_model(first),
            "second": to_model(second),
            "middle": to_model(middle),
            "t": torch.tensor((m - i) / (j - i), dtype=torch.float32),
        }


class VaeClips(torch.utils.data.Dataset):
    """One random clip of ``frames`` frames per episode and access: a random stride from 1 (contiguous video) to
    the widest that fits (key-frame-like jumps), a random start. ``video`` is ``(3, frames, H, W)``."""

    def __init__(self, prepared_file: str | Path, frames: int):
        self.reader = EpisodeReader(prepared_file)
        self.frames = frames
        if frames > self.reader.num_frames:
            raise ValueError(f"clip of {frames} frames from episodes of {self.reader.num_frames}")

    def __len__(self) -> int:
        return self.reader.num_episodes

    def __getitem__(self, item: int) -> Dict[str, torch.Tensor]:
        span = self.reader.num_frames - 1
        widest = span // max(1, self.frames - 1)
        stride = int(torch.randint(1, widest + 1, ()).item()) if self.frames > 1 else 1
        start = int(torch.randint(0, span - stride * (self.frames - 1) + 1, ()).item())
        clip = self.reader.frames_at(item, range(start, start + stride * (self.frames - 1) + 1, stride))
        return {"video": to_model(clip).movedim(0, 1)}  # (T, 3, H, W) -> (3, T, H, W)
