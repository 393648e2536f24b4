"""Digests of pretrained weights, recomputed only when the files change.

A training fingerprint holds the content digest of every weights file or folder the model starts from
(:func:`kw.training.run.train_and_save`), so weights replaced in place never resume another run's checkpoints.
Hashing CogVideoX1.5-5B-I2V's folder reads tens of GB, at every start of the stage and on every process. So the
digests are recorded beside the checkpoints (``<checkpoint_dir>/weight_digests.json``) with each file's size and
modification time, and reused while those are unchanged: the assumption DVC's own state cache makes for the same
files. A digest is always :func:`kw.io.file_digest`'s value, cached or not.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Dict, List

from kw.io import atomic_path, file_digest

RECORD = "weight_digests.json"

log = logging.getLogger(__name__)


def signature(path: Path) -> List[list]:
    """``[[relative path, size in bytes, mtime in ns], ...]`` of ``path`` (a file, or a folder's files, sorted)."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return [[p.name if p == path else str(p.relative_to(path)), p.stat().st_size, p.stat().st_mtime_ns] for p in files]


class WeightDigests:
    """``digests[path]``: the content digest of ``path``, from the record in ``folder`` while the files' sizes and
    times match it, else computed (and recorded by :meth:`save`)."""

    def __init__(self, folder: str | Path):
        self.record = Path(folder) / RECORD
        self.entries: Dict[str, dict] = {}
        if self.record.is_file():
            try:
                self.entries = json.loads(self.record.read_text())
            except ValueError:  # a record cut short is only a cache: recompute
                log.warning("%s: unreadable, digests recomputed", self.record)
        self.changed = False

    def __getitem__(self, path: str | Path) -> str:
        resolved = Path(path).resolve()
        key, sig = str(resolved), signature(resolved)
        entry = self.entries.get(key)
        if entry is not None and entry.get("signature") == sig:
            return entry["md5"]
        log.info("hashing %s (%d files)", path, len(sig))
        md5 = file_digest(resolved)
        self.entries[key] = {"signature": sig, "md5": md5}
        self.changed = True
        return md5

    def save(self) -> None:
        """Write the record (only if a digest was computed), under a temporary name and renamed."""
        if not self.changed:
            return
        self.record.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(self.record) as tmp:
            tmp.write_text(json.dumps(self.entries, indent=1, sort_keys=True))
        self.changed = False
