"""Artifact I/O: atomic writes, JSON metadata, checked HDF5 opening.

Every artifact is written to a temporary sibling path (``<name>.tmp-<pid>``) and renamed into place only once
complete, so a killed or failed stage never leaves a half-written output behind; an existing artifact at the
destination is replaced only at that final rename. A process killed outright (SIGKILL, a lost node) cannot
delete its temporary sibling: the next write of the same artifact removes every ``<name>.tmp-<pid>`` /
``<name>.old-<pid>`` sibling whose process is gone, so reruns do not pile up debris beside the outputs.

Only an artifact of the same kind is replaced: a file by a file, a folder (a stage's own output) by a folder.
Writing a file where a folder is, or a folder where a file is, is an :class:`InputError` before anything is
written, so no write ever deletes what its caller did not make (``kw ... --output some_folder``). Only regular files
are replaced: a device node, FIFO or socket at the destination (``--output /dev/null``, directly or through a
symlink) is refused, since renaming over it would replace the node itself.

A call that writes several files (``kw predict``) stages them in one temporary folder (:func:`atomic_files`) and
moves them into place only once all are complete, so a failure part-way (a full disk) leaves the previous set as
it was, never a mix of two calls' files.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any, Iterable, Iterator

from kw.errors import DISK_FULL, InputError, no_room
from kw.faults import fault_point


def _tmp_sibling(path: Path) -> Path:
    return path.with_name(f"{path.name}.tmp-{os.getpid()}")


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` still runs. A killed process stays a zombie until its parent (often init, after
    a SIGKILL took its parent too) reaps it; a zombie writes nothing, so it counts as gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False
    except (OSError, IndexError):  # no procfs (macOS): ask the kernel
        pass
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_siblings(path: str | Path) -> list:
    """Delete the temporary siblings of ``path`` left by processes that no longer run; returns them."""
    path = Path(path)
    pattern = re.compile(re.escape(path.name) + r"\.(tmp|old)-(\d+)$")
    stale = []
    if path.parent.is_dir():
        for sibling in path.parent.iterdir():
            match = pattern.match(sibling.name)
            if match and int(match.group(2)) != os.getpid() and not pid_alive(int(match.group(2))):
                _remove(sibling)
                stale.append(sibling)
    return stale


def _name_disk_full(err: BaseException, path: Path) -> None:
    """A write that found no room (full disk, quota, ``ulimit -f``) raised without a file name (a bare
    ``write``) or naming the temporary file (libhdf5's message): raise it as an ``OSError`` naming the artifact,
    so the one-line error says which."""
    code = no_room(err)
    if code is not None and not (isinstance(err, OSError) and err.errno == code and err.filename):
        raise OSError(code, os.strerror(code), str(path)) from None


def _is_real_dir(path: Path) -> bool:
    return path.is_dir() and not path.is_symlink()


def check_writable(path: str | Path, is_dir: bool = False) -> None:
    """An :class:`InputError` naming ``path`` unless a file (``is_dir`` False) or a folder can be written there
    by :func:`atomic_path`: nothing there yet, or something of the same kind, inside a folder (or a path where
    one can be made). Callers with slow work ahead call it first, so a bad output path fails in a second."""
    path = Path(path)
    if path.exists() and not path.is_dir() and not path.is_file():
        raise InputError(
            f"{path}: is a device, FIFO or socket, not a regular file: not replaced (name a file to write)"
        )
    if not is_dir and _is_real_dir(path):
        raise InputError(f"{path}: is a folder, not a file: name the file to write (the folder is left as it is)")
    if is_dir and path.exists() and not path.is_dir():
        raise InputError(f"{path}: is a file, not a folder: name a folder to write (the file is left as it is)")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InputError(f"{path}: cannot be written, {parent} is a file, not a folder")
            break


@contextlib.contextmanager
def atomic_path(path: str | Path, is_dir: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write ``path`` into; rename it into place on success, delete it on error.

    With ``is_dir`` the temporary path is created as an empty directory first.
    """
    path = Path(path)
    check_writable(path, is_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_siblings(path)
    tmp = _tmp_sibling(path)
    _remove(tmp)
    if is_dir:
        tmp.mkdir()
    try:
        yield tmp
    except BaseException as err:
        _remove(tmp)
        _name_disk_full(err, path)
        raise
    fault_point(f"io.rename:{path.name}")
    try:
        check_writable(path, is_dir)  # again: something may have appeared there while the artifact was written
    except InputError:
        _remove(tmp)
        raise
    if _is_real_dir(path):
        # os.replace cannot replace a non-empty directory: move the old one aside, then drop it.
        old = path.with_name(f"{path.name}.old-{os.getpid()}")
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old)
    else:
        os.replace(tmp, path)


@contextlib.contextmanager
def atomic_files(folder: str | Path, names: Iterable[str]) -> Iterator[Path]:
    """Yield a staging folder to write the files ``names`` into; once the block ends without error, move each into
    ``folder`` (made if missing; its other files are left alone). On error nothing in ``folder`` changes and the
    staging folder is deleted. Every destination is checked first, so a bad path fails before any work."""
    folder, names = Path(folder), list(names)
    check_writable(folder, is_dir=True)
    for name in names:
        check_writable(folder / name)
    folder.mkdir(parents=True, exist_ok=True)
    staging_name = folder / ".kw-staging"  # inside the folder: the final renames stay on one file system
    remove_stale_siblings(staging_name)
    staging = _tmp_sibling(staging_name)
    _remove(staging)
    staging.mkdir()
    try:
        try:
            yield staging
        except OSError as err:  # name the file as the user will look for it, not its staging copy
            if err.errno in DISK_FULL:
                name = Path(err.filename).name if err.filename else ""
                raise OSError(err.errno, err.strerror, str(folder / name if name in names else folder)) from None
            raise
        missing = [n for n in names if not (staging / n).is_file()]
        if missing:
            raise RuntimeError(f"{folder}: {', '.join(missing)} not written")  # a caller's bug, not bad input
        for name in names:
            check_writable(folder / name)  # again: something may have appeared there meanwhile
        fault_point(f"io.rename:{folder.name}")
        for name in names:  # renames need no space: once here, the set lands whole
            os.replace(staging / name, folder / name)
    finally:
        _remove(staging)


def open_h5(path: str | Path, what: str, keys: Iterable[str] = (), attrs: Iterable[str] = ()):
    """Open an HDF5 artifact read-only, checking it has ``keys`` (datasets/groups) and ``attrs``; a missing,
    truncated or foreign file is an :class:`InputError` naming it (``what`` says which artifact it should be)."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {what} not found")
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: {what} is not a readable HDF5 file (truncated or corrupt?): {err}") from None
    missing = [k for k in keys if k not in f] + [f"attrs[{a}]" for a in attrs if a not in f.attrs]
    if missing:
        f.close()
        raise InputError(f"{path}: {what} lacks {', '.join(missing)} (written by another version? rerun its stage)")
    return f


def create_h5(path: str | Path):
    """A new HDF5 file for an artifact written once, front to back, with small caches: caching chunks that are
    never re-read buys nothing, and HDF5's defaults (1 MiB of chunks per dataset, an adaptive metadata cache up to
    32 MiB) grew a writer by ~70 MiB over 5,000 episodes before levelling off (benchmarks/bench_memory.py)."""
    import h5py

    f = h5py.File(path, "w", libver="v110", rdcc_nbytes=1 << 18)
    mdc = f.id.get_mdc_config()
    mdc.set_initial_size, mdc.initial_size, mdc.min_size, mdc.max_size = True, 1 << 20, 1 << 19, 1 << 21
    f.id.set_mdc_config(mdc)
    return f


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as stable (sorted, indented) JSON, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")


def read_json(path: str | Path) -> Any:
    """A JSON artifact; missing or malformed is an :class:`InputError` naming the file."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: not valid JSON ({err})") from None


def tree_size(path: str | Path) -> int:
    """Total bytes of the regular files under ``path`` (or of ``path`` itself)."""
    path = Path(path)
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def file_digest(path: str | Path, chunk: int = 1 << 20) -> str:
    """MD5 of a file's bytes, or of a folder's files (relative paths and contents, sorted): DVC's notion of
    "the same data", used to decide whether a training checkpoint belongs to this run."""
    import hashlib

    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    digest = hashlib.md5()
    for p in files:
        digest.update(str(p.relative_to(path) if p != path else p.name).encode())
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(chunk), b""):
                digest.update(block)
    return digest.hexdigest()
