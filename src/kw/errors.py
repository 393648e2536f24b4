"""Errors that mean "the user's input is wrong" (as opposed to a bug), and the stage entry point that reports them.

A stage fails on bad input with one line naming the file, episode, key or parameter (exit status 2), never a
traceback from deep inside a library; unexpected errors keep their traceback (exit status 1).
"""

from __future__ import annotations

import logging
import sys
from typing import Callable


class InputError(ValueError):
    """Bad input data or parameters; the message names the file, episode, key or parameter and its value."""


def one_line(err: BaseException) -> str:
    """``err``'s message as one printable line: line breaks (a file name may hold one) and undecodable bytes of
    file names (surrogates) shown as escapes, so that printing it can neither fail nor span lines."""
    text = str(err).replace("\r", "\\r").replace("\n", "\\n")
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def run_stage(name: str, main: Callable[[list], None], argv: list | None = None) -> None:
    """Run a ``stages/<name>.py`` ``main(argv)`` with logging set up; an :class:`InputError` ends the process with
    ``<name>: error: <message>`` on stderr and exit status 2."""
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s",
                        stream=sys.stderr)
    try:
        main(sys.argv[1:] if argv is None else argv)
    except InputError as err:
        print(f"{name}: error: {one_line(err)}", file=sys.stderr)
        sys.exit(2)
