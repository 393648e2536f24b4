"""Errors that mean "the user's input is wrong" (as opposed to a bug), and the stage entry point that reports them.

A stage fails on bad input with one line naming the file, episode, key or parameter (exit status 2), never a
traceback from deep inside a library; so does a write the machine has no room for (:func:`disk_full`).
Unexpected errors keep their traceback (exit status 1).
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import re
import sys
from typing import Callable, Iterator, Optional

# Held (shared) by every stage while it runs, in the repository it runs in: DVC releases its own lock while a
# stage's command runs, so `kw params --output params.yaml` asks for this one too (kw.tools.cli).
STAGE_LOCK = os.path.join(".dvc", "tmp", "kw-stage.lock")


class InputError(ValueError):
    """Bad input data or parameters; the message names the file, episode, key or parameter and its value."""


def one_line(err: BaseException) -> str:
    """``err``'s message as one printable line: line breaks (a file name may hold one) and undecodable bytes of
    file names (surrogates) shown as escapes, so that printing it can neither fail nor span lines."""
    text = str(err).replace("\r", "\\r").replace("\n", "\\n")
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


DISK_FULL = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is used up",
    errno.EFBIG: "the file-size limit is reached (ulimit -f)",
}


# libhdf5 reports a failed write in its message ("file write failed: ..., filename = '...', errno = 27, ..."), raised
# by h5py as RuntimeError or OSError without an errno of its own.
HDF5_WRITE_FAILED = re.compile(r"file write failed.*?filename = '(?P<file>[^']*)'.*?errno = (?P<errno>\d+)", re.S)


# torch.save's zip writer checks each write's length and reports a short one without an errno.
TORCH_SHORT_WRITE = re.compile(r"unexpected pos \d+ vs \d+|PytorchStreamWriter failed writing file")


def no_room(err: BaseException) -> Optional[int]:
    """The errno (ENOSPC, EDQUOT or EFBIG) when ``err`` says a write found no room, from the OS, libhdf5 or
    torch.save (whose short write carries no errno: EFBIG under a finite ``ulimit -f``, else ENOSPC); None
    otherwise."""
    if isinstance(err, OSError) and err.errno in DISK_FULL:
        return err.errno
    if not isinstance(err, (OSError, RuntimeError)):
        return None
    found = HDF5_WRITE_FAILED.search(str(err))
    if found and int(found["errno"]) in DISK_FULL:
        return int(found["errno"])
    if TORCH_SHORT_WRITE.search(str(err)):
        import resource

        limited = resource.getrlimit(resource.RLIMIT_FSIZE)[0] != resource.RLIM_INFINITY
        return errno.EFBIG if limited else errno.ENOSPC
    return None


def disk_full(err: BaseException) -> Optional[str]:
    """One line for an error that says the machine has no room to write (a full disk, a quota, a file-size
    limit), naming the file; None for any other error. Writes go to temporary names (:mod:`kw.io`), so what was
    being written is gone and the previous artifact is as it was: the line says to free space and rerun."""
    code = no_room(err)
    if code is None:
        return None
    found = None if isinstance(err, OSError) and err.errno == code else HDF5_WRITE_FAILED.search(str(err))
    filename = found["file"] if found else getattr(err, "filename", None)  # torch names no file
    where = f"{filename}: " if filename else ""
    return one_line(
        f"{where}not written, {DISK_FULL[code]} ({os.strerror(code)}); nothing half-written was kept: "
        "free space and rerun"
    )


def exit_now(code: int) -> None:
    """Flush the logs and streams, then end the process without Python's shutdown: after a write that found no
    room, libhdf5 flushes its still-open file again at exit and crashes (SIGSEGV) over the one-line error."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


@contextlib.contextmanager
def stage_lock() -> Iterator[None]:
    """Hold :data:`STAGE_LOCK` (a shared flock: stages of one run may overlap) for the stage's duration, where the
    working directory is a DVC repository; elsewhere (a test calling a stage's ``main``) nothing is held."""
    if not os.path.isdir(os.path.dirname(STAGE_LOCK)):
        yield
        return
    import fcntl

    with open(STAGE_LOCK, "a") as held:
        fcntl.flock(held, fcntl.LOCK_SH)
        yield


def run_stage(name: str, main: Callable[[list], None], argv: list | None = None) -> None:
    """Run a ``stages/<name>.py`` ``main(argv)`` with logging set up; an :class:`InputError` ends the process with
    ``<name>: error: <message>`` on stderr and exit status 2."""
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s", stream=sys.stderr)
    try:
        with stage_lock():
            main(sys.argv[1:] if argv is None else argv)
    except InputError as err:
        print(f"{name}: error: {one_line(err)}", file=sys.stderr)
        sys.exit(2)
    except (OSError, RuntimeError) as err:
        if disk_full(err) is None:
            raise
        print(f"{name}: error: {disk_full(err)}", file=sys.stderr)
        exit_now(2)
