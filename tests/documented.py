"""The shell commands the README and ``docs/*.md`` give, read as a reader would copy them (for
tests/test_doc_commands.py and the e2e tests that run a documented command as written)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(?:bash|sh|shell|console)\n(.*?)^```", re.M | re.S)


def shell_lines(page: Path) -> list:
    """The commands of ``page``'s shell blocks: backslash continuations joined, ``# comments`` dropped, split
    into words as the shell would."""
    lines = []
    for block in FENCE.findall(page.read_text()):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] != "$":
                lines.append(words)
    return lines


def commands(program: str, sub: tuple = ()) -> list:
    """``(page name, words)`` of every documented command that starts with ``program`` (and ``sub``)."""
    found = []
    for page in PAGES:
        for words in shell_lines(page):
            if words[: 1 + len(sub)] == [program, *sub]:
                found.append((page.name, words))
    return found


def set_overrides(words: list) -> list:
    """The ``-S`` / ``--set-param`` values of a ``dvc exp run`` command."""
    return [words[i + 1] for i, w in enumerate(words[:-1]) if w in ("-S", "--set-param")]
