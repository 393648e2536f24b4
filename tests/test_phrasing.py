"""The guides and the code describe the current state: no issue numbers, no "the new default" or "before this change"
(which go stale the day they are written), and prose wrapped at 120 columns. The dated log under ``docs/history/``
is history by design and exempt; it says so in its first lines."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
GUIDES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), *sorted((REPO / "benchmarks").glob("*.md"))]
CODE = sorted(p for d in ("src", "stages", "tests", "benchmarks", "conf", "hydra_plugins")
              for p in (REPO / d).rglob("*") if p.suffix in (".py", ".yaml", ".sh") and p.name != "test_phrasing.py")
STALE = re.compile(r"\bissues? #?\d+|\b(?:the )?(?:new|previous|old|earlier|former) default\b|\bbefore this change\b|"
                   r"\bnot the default yet\b|\ba day later\b|\b(?:last|this) (?:round|session)\b|\bround (?:one|two)\b",
                   re.I)
PROSE_WIDTH = 120


def stale_phrases(text: str) -> list:
    """``(line number, phrase)`` of every phrase that dates the text it is in."""
    return [(text.count("\n", 0, m.start()) + 1, m.group(0)) for m in STALE.finditer(text)]


def long_prose_lines(text: str, width: int = PROSE_WIDTH) -> list:
    """Line numbers of Markdown prose longer than ``width``: code blocks, table rows and HTML comments (the
    docs-numbers markers) are exempt."""
    found, code = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("```"):
            code = not code
        elif not code and not line.startswith(("|", "<!--")) and len(line) > width:
            found.append(number)
    return found


def test_the_rules_can_fail():
    assert stale_phrases("as measured in issue 13, the new default\nbefore this change") == \
        [(1, "issue 13"), (1, "the new default"), (2, "before this change")]
    assert stale_phrases("a default of 0; tissue 3; the defaults") == []
    assert long_prose_lines("short\n" + "x " * 70 + "\n| " + "y " * 90 + "|\n```\n" + "z" * 200 + "\n```\n") == [2]


@pytest.mark.parametrize("path", GUIDES + CODE, ids=lambda p: str(p.relative_to(REPO)))
def test_no_phrase_dates_the_text(path):
    assert stale_phrases(path.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("page", GUIDES, ids=lambda p: str(p.relative_to(REPO)))
def test_prose_is_wrapped(page):
    assert long_prose_lines(page.read_text(encoding="utf-8")) == []
