"""The generator's training data: VAE latents of the key-frame clips, encoded once, read per sample.

The frozen VAE encodes each training clip once (``kw.generator.model.encode_clip_batches``); where the latents
are kept is ``train_generator.latent_cache``:

- ``memory`` (tiny, smoke): one tensor per field, a few MB.
- ``disk`` (full): an HDF5 file ``<checkpoint_dir>/latents-<key>.h5`` written batch by batch while clips stream
  from the prepared split, then read one sample at a time, so neither the clips nor their latents are ever all in
  memory (at CogVideoX1.5's 768x1360, 17 key frames are ~37 MB of pixels and ~3 MB of latents per clip). The key
  hashes everything the latents depend on (data digests, VAE, noise settings, seed, code), so a killed run
  reuses a finished cache and a changed one encodes anew; the file is renamed into place only when complete.

Layout of the file: ``latent_mean``, ``latent_std``, ``image_latents`` ``(N, T', C, h, w) float32`` (one chunk
per clip), as :func:`kw.generator.model.cache_clips` returns them in memory.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Dict, Iterable, Mapping

import numpy as np
import torch

from kw.io import atomic_path, create_h5, open_h5

log = logging.getLogger(__name__)

FIELDS = ("latent_mean", "latent_std", "image_latents")


def cache_key(inputs: Mapping[str, object]) -> str:
    """A short digest of what the latents depend on (JSON-serialisable values)."""
    return hashlib.sha256(json.dumps(inputs, sort_keys=True, default=str).encode()).hexdigest()[:16]


def write_latent_file(path: str | Path, batches: Iterable[Dict[str, torch.Tensor]], count: int) -> Path:
    """Stream per-batch latent dicts (each field ``(B, T', C, h, w)``) into ``path``, atomically; ``count`` clips."""
    path = Path(path)
    written = 0
    with atomic_path(path) as tmp, create_h5(tmp) as f:
        for batch in batches:
            b = len(batch[FIELDS[0]])
            for name in FIELDS:
                value = batch[name].detach().float().cpu().numpy()
                if name not in f:
                    f.create_dataset(name, (count, *value.shape[1:]), np.float32, chunks=(1, *value.shape[1:]))
                f[name][written : written + b] = value
            written += b
        if written != count:
            raise ValueError(f"{path}: {written} clips encoded, {count} expected")
    return path


class LatentFile(Mapping):
    """Read-only, lazily opened view of a latent file: ``store[field][i]`` -> ``(T', C, h, w) float32`` tensor.
    Pickles without its handle (for data-loader workers)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._h5 = None
        with open_h5(self.path, "latent cache", keys=FIELDS) as f:
            self._len = int(f[FIELDS[0]].shape[0])

    def h5(self):
        """The open HDF5 file (opened on first use, in the process that reads)."""
        if self._h5 is None:
            self._h5 = open_h5(self.path, "latent cache", keys=FIELDS)
        return self._h5

    def __getitem__(self, name: str) -> "_Rows":
        if name not in FIELDS:
            raise KeyError(name)
        return _Rows(self, name)

    def __iter__(self):
        return iter(FIELDS)

    def __len__(self) -> int:
        return len(FIELDS)

    def rows(self) -> int:
        return self._len

    def __getstate__(self):
        return {**self.__dict__, "_h5": None}  # an open HDF5 handle does not pickle


class _Rows:
    def __init__(self, store: LatentFile, name: str):
        self.store, self.name = store, name

    def __getitem__(self, i: int) -> torch.Tensor:
        return torch.from_numpy(self.store.h5()[self.name][int(i)])

    def __len__(self) -> int:
        return self.store.rows()


def disk_cache(folder: str | Path, key: str, batches: Iterable[Dict[str, torch.Tensor]], count: int) -> LatentFile:
    """The latent file for ``key`` in ``folder``: reused when present, else written from ``batches``; files of
    other keys there are removed (one cache per run configuration)."""
    folder = Path(folder)
    path = folder / f"latents-{key}.h5"
    for other in folder.glob("latents-*.h5"):
        if other != path:
            other.unlink()
    if path.is_file():
        log.info("latent cache: reusing %s", path)
    else:
        folder.mkdir(parents=True, exist_ok=True)
        log.info("latent cache: encoding %d clips into %s", count, path)
        write_latent_file(path, batches, count)
    return LatentFile(path)
