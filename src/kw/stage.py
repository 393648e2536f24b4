"""Shared entry-point plumbing for ``stages/*.py``: logging, and clean errors for bad input.

A stage fails on bad input with one line naming the file, episode, key or parameter (exit status 2), never a
traceback from deep inside a library; unexpected errors keep their traceback (exit status 1).
"""

from __future__ import annotations

import logging
import sys
from typing import Callable

from kw.errors import InputError


def run_stage(name: str, main: Callable[[list], None], argv: list | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(message)s",
                        stream=sys.stderr)
    try:
        main(sys.argv[1:] if argv is None else argv)
    except InputError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        sys.exit(2)
