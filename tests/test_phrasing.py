"""The guides and the code describe the current state: no issue numbers, no "the new default" or "before this change"
(which go stale the day they are written), and prose wrapped at 120 columns. The dated log under ``docs/history/``
is history by design and exempt; it says so in its first lines. The README and the guides read in a plain editor:
no line past 120 columns outside code blocks, table rows included, but for the tables ``kw docs-numbers`` rewrites
and the hand-written tables listed in ``UNWRAPPED_TABLES``."""

import re
from pathlib import Path

import pytest

from kw.tools.docs_numbers import quoted_tables

REPO = Path(__file__).resolve().parents[1]
GUIDES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md")), *sorted((REPO / "benchmarks").glob("*.md"))]
CODE = sorted(
    p
    for d in ("src", "stages", "tests", "benchmarks", "conf", "hydra_plugins")
    for p in (REPO / d).rglob("*")
    if p.suffix in (".py", ".yaml", ".sh") and p.name != "test_phrasing.py"
)
STALE = re.compile(
    r"\bissues? #?\d+|\b(?:the )?(?:new|previous|old|earlier|former) default\b|\bbefore this change\b|"
    r"\bnot the default yet\b|\ba day later\b|\b(?:last|this) (?:round|session)\b|\bround (?:one|two)\b",
    re.I,
)
PROSE_WIDTH = 120
# the README and every page under docs/ but the dated log (docs/history/, not wrapped)
PAGES = [
    REPO / "README.md",
    *sorted(p for p in (REPO / "docs").rglob("*.md") if "history" not in p.relative_to(REPO / "docs").parts),
]
# Hand-written tables whose rows still run past 120 columns, by page and header row; a table turned into a readable
# form (a bullet per row, as in docs/architecture.md and docs/reliability.md) leaves this list.
UNWRAPPED_TABLES = {
    "README.md": ("| stage | what it does |", "| profile | for | models | hardware |"),
    "docs/results.md": (
        "| row | what it is |",
        "| variant | K | generate TFLOP | gap TFLOP | interpolate TFLOP | "
        "total TFLOP | speed-up (counted) | speed-up (paper, timed) | gaps + interp. share |",
    ),
    "docs/tiny-settings.md": ("| key | value | why |",),
    "docs/experiments.md": (
        "| experiment | overrides | `train_arrangements` (training demos) | steps | val object | "
        "val placed | val PSNR / SSIM | VAE val object |",
    ),
}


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


def outside_code(lines: list) -> list:
    """Indices of the lines outside fenced code blocks (fenced by three backticks or tildes, indented or not)."""
    kept, fence = [], None
    for i, line in enumerate(lines):
        mark = line.lstrip()[:3]
        if mark in ("```", "~~~"):
            fence = mark if fence is None else (None if mark == fence else fence)
        elif fence is None:
            kept.append(i)
    return kept


def tables(lines: list) -> list:
    """``(header row, indices of the table's lines)`` of each Markdown table outside code blocks."""
    found = []
    for i in outside_code(lines):
        if lines[i].startswith("|"):
            if found and found[-1][1][-1] == i - 1:
                found[-1][1].append(i)
            else:
                found.append((lines[i], [i]))
    return found


def long_lines(text: str, unwrapped_tables=(), width: int = PROSE_WIDTH) -> list:
    """Line numbers of lines longer than ``width`` outside fenced code blocks. Exempt: the tables ``kw docs-numbers``
    rewrites (its marker comment, which must stay one line, the header, the rule and the rows it refreshes); the
    rows of a table whose header row is in ``unwrapped_tables``; a line with no space in it (a URL or link reference
    that cannot be broken)."""
    lines = text.splitlines()
    exempt = set()
    for marker, _, _, body in quoted_tables(lines):
        exempt.update([marker, marker + 1, marker + 2, *body])
    for header, rows in tables(lines):
        if header in unwrapped_tables:
            exempt.update(rows)
    return [i + 1 for i in outside_code(lines) if len(lines[i]) > width and i not in exempt and " " in lines[i].strip()]


def test_the_rules_can_fail():
    assert stale_phrases("as measured in issue 13, the new default\nbefore this change") == [
        (1, "issue 13"),
        (1, "the new default"),
        (2, "before this change"),
    ]
    assert stale_phrases("a default of 0; tissue 3; the defaults") == []
    assert long_prose_lines("short\n" + "x " * 70 + "\n| " + "y " * 90 + "|\n```\n" + "z" * 200 + "\n```\n") == [2]


def test_the_line_rule_can_fail():
    long_row = "| a | " + "y " * 70 + "|"
    page = [
        "short",
        "x " * 70,  # 2: prose
        "",
        "| a | b |",
        "|---|---|",
        long_row,  # 6: a hand-written table's row
        "",
        "<!-- " + "z " * 70 + "-->",  # 8: a comment that is no quotes marker
        "",
        "<!-- quotes metrics/eval.json: " + "{row}/psnr " * 12 + "-->",  # a docs-numbers table: exempt
        "| row | held-out PSNR |",
        "|---|---|",
        "| keyworld " + "(the world model) " * 7 + "| 15.92 |",
        "",
        "~~~",
        "z " * 70,
        "~~~",
        "```text",
        "z " * 70,
        "```",  # code blocks: exempt
        "https://example.org/" + "p" * 120,  # no space: exempt
        "",
        "| c | d |",
        "|---|---|",
        long_row,
    ]  # 25: the same row, in a listed table
    text = "\n".join(page) + "\n"
    assert long_lines(text) == [2, 6, 8, 25]
    assert long_lines(text, unwrapped_tables=("| c | d |",)) == [2, 6, 8]


@pytest.mark.parametrize("path", GUIDES + CODE, ids=lambda p: str(p.relative_to(REPO)))
def test_no_phrase_dates_the_text(path):
    assert stale_phrases(path.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("page", GUIDES, ids=lambda p: str(p.relative_to(REPO)))
def test_prose_is_wrapped(page):
    assert long_prose_lines(page.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_line_is_longer_than_120_columns(page):
    """Lists and prose, not tables, where a row would run past 120 columns (see :func:`long_lines` for what is
    exempt)."""
    name = str(page.relative_to(REPO))
    assert long_lines(page.read_text(encoding="utf-8"), UNWRAPPED_TABLES.get(name, ())) == []


@pytest.mark.parametrize("name", sorted(UNWRAPPED_TABLES))
def test_each_unwrapped_table_is_still_there_and_still_wide(name):
    """An entry of ``UNWRAPPED_TABLES`` goes once its table is converted or fits, so the list cannot hide a new one."""
    lines = (REPO / name).read_text(encoding="utf-8").splitlines()
    wide = {header for header, rows in tables(lines) if any(len(lines[i]) > PROSE_WIDTH for i in rows)}
    assert set(UNWRAPPED_TABLES[name]) <= wide, set(UNWRAPPED_TABLES[name]) - wide
