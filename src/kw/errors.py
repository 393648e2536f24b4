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


DISK_FULL = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is used up",
             errno.EFBIG: "the file-size limit is reached (ulimit -f)"}


def disk_full(err: BaseException) -> Optional[str]:
    """One line for an ``OSError`` that says the machine has no room to write (a full disk, a quota, a file-size
    limit), naming the file; None for any other error. Writes go to temporary names (:mod:`kw.io`), so what was
    being written is gone and the previous artifact is as it was: the line says to free space and rerun."""
    if not isinstance(err, OSError) or err.errno not in DISK_FULL:
        return None
    where = f"{err.filename}: " if err.filename else ""
    return one_line(f"{where}not written, {DISK_FULL[err.errno]} ({err.strerror}); nothing half-written was kept: "
                    "free space and rerun")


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
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s",
                        stream=sys.stderr)
    try:
        with stage_lock():
            main(sys.argv[1:] if argv is None else argv)
    except InputError as err:
        print(f"{name}: error: {one_line(err)}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:
        if disk_full(err) is None:
            raise
        print(f"{name}: error: {disk_full(err)}", file=sys.stderr)
        sys.exit(2)
