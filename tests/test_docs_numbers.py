"""The README and ``docs/`` quote the committed metrics: every table under a ``<!-- quotes FILE: COLUMNS -->`` comment
must equal ``FILE`` (one of ``metrics/*.json``) cell by cell, so the front page and the docs cannot drift from the
run they describe.

``COLUMNS`` has one entry per table column after the first; an entry is comma-separated metric keys, one per number
in the cell (``16.01 / 0.681 / 0.00``). ``{row}`` is the row's own key: its first cell up to `` (``, lower-case,
``" - "`` -> ``-``, ``", "`` -> ``/``, spaces -> ``_`` (``keyworld - static, object accuracy`` ->
``keyworld-static/object_accuracy``). A key ending ``/ci`` is a claim, ``difference [low, high]``, and its cell says
``not significant`` exactly when the interval holds 0. A cell is ``-`` exactly when the file has no such metric.
Each number is compared at the decimals it is written with, at least two.
"""

import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"<!-- quotes (metrics/[\w.]+): (.+?) -->")
NUMBER = re.compile(r"[+-]?\d+\.\d+")
PAGES = sorted([REPO / "README.md", *(REPO / "docs").glob("*.md")])


def row_key(cell: str) -> str:
    text = cell.strip().strip("`*").split(" (")[0].lower()
    return text.replace(" - ", "-").replace(", ", "/").replace(" ", "_").replace("`", "")


def quoted_tables(page: Path):
    """``(line number, metrics file, column specs, rows)`` for each quoting table of ``page``; rows are cell lists."""
    lines = page.read_text().splitlines()
    for i, line in enumerate(lines):
        match = MARKER.search(line)
        if not match:
            continue
        table = []
        for row in lines[i + 3:]:  # the marker, the header, the |---| line
            if not row.startswith("|"):
                break
            table.append([c.strip() for c in row.strip().strip("|").split("|")])
        yield i + 1, match.group(1), match.group(2).split(), table


def check_cell(cell: str, spec: str, row: str, metrics: dict) -> None:
    keys = [k.replace("{row}", row) for k in spec.split(",")]
    expected = []
    for key in keys:
        parts = [f"{key[:-3]}/{p}" for p in ("difference", "low", "high")] if key.endswith("/ci") else [key]
        expected.append([metrics.get(p) for p in parts])
    if all(v is None for values in expected for v in values):
        assert cell == "-", f"{keys}: not in the metrics, but the cell says {cell!r}"
        return
    numbers = NUMBER.findall(cell)
    flat = [v for values in expected for v in values]
    assert len(numbers) == len(flat) and None not in flat, f"{keys}: cell {cell!r}, metrics {flat}"
    for text, value in zip(numbers, flat):
        decimals = len(text.split(".")[1])
        assert decimals >= 2, f"{keys}: {text} is quoted with fewer than two decimals"
        assert float(text) == round(value, decimals), f"{keys}: the cell says {text}, the metrics {value}"
    for key, values in zip(keys, expected):
        if key.endswith("/ci"):
            holds_zero = values[1] <= 0 <= values[2]
            assert ("not significant" in cell) == holds_zero, f"{key}: {cell!r} with interval {values[1:]}"


CASES = [(page, *table) for page in PAGES for table in quoted_tables(page)]


def test_the_readme_and_the_results_page_quote_the_metrics():
    quoting = {page.name for page, *_ in CASES}
    assert {"README.md", "results.md"} <= quoting
    assert sum(len(rows) for *_, rows in CASES) >= 20


@pytest.mark.parametrize("page, line, source, specs, rows", CASES,
                         ids=[f"{c[0].name}:{c[1]}" for c in CASES])
def test_a_quoting_table_equals_its_metrics_file(page, line, source, specs, rows):
    metrics = json.loads((REPO / source).read_text())
    assert rows, f"{page.name}:{line}: no table under the marker"
    for cells in rows:
        assert len(cells) == len(specs) + 1, f"{page.name}:{line}: {cells} against {len(specs)} quoted columns"
        for cell, spec in zip(cells[1:], specs):
            check_cell(cell, spec, row_key(cells[0]), metrics)


@pytest.mark.parametrize("cell, spec, ok", [
    ("16.53", "keyworld/psnr", True), ("16.54", "keyworld/psnr", False), ("16.5", "keyworld/psnr", False),
    ("-", "keyworld/psnr", False), ("-", "keyworld/nothing", True), ("1.00", "keyworld/nothing", False),
    ("16.53 / 0.71", "keyworld/psnr,keyworld/ssim", True), ("16.53", "keyworld/psnr,keyworld/ssim", False),
    ("+0.50 [0.20, 0.80]", "a-b/psnr/ci", True), ("+0.50 [0.20, 0.80], not significant", "a-b/psnr/ci", False),
    ("+0.50 [0.20, 0.90]", "a-b/psnr/ci", False),
    ("-0.10 [-0.30, 0.10], not significant", "c-d/psnr/ci", True), ("-0.10 [-0.30, 0.10]", "c-d/psnr/ci", False),
])
def test_the_check_can_fail(cell, spec, ok):
    metrics = {"keyworld/psnr": 16.528781, "keyworld/ssim": 0.706427,
               "a-b/psnr/difference": 0.5, "a-b/psnr/low": 0.2, "a-b/psnr/high": 0.8,
               "c-d/psnr/difference": -0.1, "c-d/psnr/low": -0.3, "c-d/psnr/high": 0.1}
    if ok:
        check_cell(cell, spec, "unused", metrics)
    else:
        with pytest.raises(AssertionError):
            check_cell(cell, spec, "unused", metrics)


def test_row_keys():
    assert row_key("keyworld - static, object accuracy") == "keyworld-static/object_accuracy"
    assert row_key("`task_mean` (mean key frames)") == "task_mean"
    assert row_key("keyworld/keyframe_psnr (dB)") == "keyworld/keyframe_psnr"
