"""The README and ``docs/`` quote the committed metrics: every table under a ``<!-- quotes FILE: COLUMNS -->`` comment
must equal ``FILE`` (one of ``metrics/*.json``) cell by cell, so the front page and the docs cannot drift from the
run they describe.

``COLUMNS`` has one entry per table column after the first; an entry is comma-separated metric keys, one per number
in the cell (``16.01 / 0.681 / 0.00``). ``{row}`` is the row's own key: its first cell up to `` (``, lower-case,
``" - "`` -> ``-``, ``", "`` -> ``/``, spaces -> ``_`` (``keyworld - static, object accuracy`` ->
``keyworld-static/object_accuracy``). A key ending ``/ci`` is a claim, ``difference [low, high]``, and its cell says
``not significant`` exactly when the interval holds 0. A cell is ``-`` exactly when the file has no such metric.
Each number is compared at the decimals it is written with, at least two. After a new run, ``kw docs-numbers``
(``kw.tools.docs_numbers``) rewrites the cells; the check here is independent of that writer.
"""

import json
import re
from pathlib import Path

import pytest

from kw.tools.docs_numbers import cells, pages, quoted_tables, refresh_cell, refresh_page, row_key

REPO = Path(__file__).resolve().parents[1]
NUMBER = re.compile(r"[+-]?\d+\.\d+")
PAGES = pages(REPO)


def quoted(page: Path):
    """``(line number, metrics file, column specs, rows)`` for each quoting table of ``page``; rows are cell lists."""
    lines = page.read_text().splitlines()
    for i, source, specs, body in quoted_tables(lines):
        yield i + 1, source, specs, [cells(lines[j]) for j in body]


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


CASES = [(page, *table) for page in PAGES for table in quoted(page)]


def test_the_readme_and_the_results_page_quote_the_metrics():
    quoting = {page.name for page, *_ in CASES}
    assert {"README.md", "results.md"} <= quoting
    assert sum(len(rows) for *_, rows in CASES) >= 20


@pytest.mark.parametrize("page, line, source, specs, rows", CASES, ids=[f"{c[0].name}:{c[1]}" for c in CASES])
def test_a_quoting_table_equals_its_metrics_file(page, line, source, specs, rows):
    metrics = json.loads((REPO / source).read_text())
    assert rows, f"{page.name}:{line}: no table under the marker"
    for row in rows:
        assert len(row) == len(specs) + 1, f"{page.name}:{line}: {row} against {len(specs)} quoted columns"
        for cell, spec in zip(row[1:], specs):
            check_cell(cell, spec, row_key(row[0]), metrics)


@pytest.mark.parametrize(
    "cell, spec, ok",
    [
        ("16.53", "keyworld/psnr", True),
        ("16.54", "keyworld/psnr", False),
        ("16.5", "keyworld/psnr", False),
        ("-", "keyworld/psnr", False),
        ("-", "keyworld/nothing", True),
        ("1.00", "keyworld/nothing", False),
        ("16.53 / 0.71", "keyworld/psnr,keyworld/ssim", True),
        ("16.53", "keyworld/psnr,keyworld/ssim", False),
        ("+0.50 [0.20, 0.80]", "a-b/psnr/ci", True),
        ("+0.50 [0.20, 0.80], not significant", "a-b/psnr/ci", False),
        ("+0.50 [0.20, 0.90]", "a-b/psnr/ci", False),
        ("-0.10 [-0.30, 0.10], not significant", "c-d/psnr/ci", True),
        ("-0.10 [-0.30, 0.10]", "c-d/psnr/ci", False),
    ],
)
def test_the_check_can_fail(cell, spec, ok):
    metrics = {
        "keyworld/psnr": 16.528781,
        "keyworld/ssim": 0.706427,
        "a-b/psnr/difference": 0.5,
        "a-b/psnr/low": 0.2,
        "a-b/psnr/high": 0.8,
        "c-d/psnr/difference": -0.1,
        "c-d/psnr/low": -0.3,
        "c-d/psnr/high": 0.1,
    }
    if ok:
        check_cell(cell, spec, "unused", metrics)
    else:
        with pytest.raises(AssertionError):
            check_cell(cell, spec, "unused", metrics)


def test_row_keys():
    assert row_key("keyworld - static, object accuracy") == "keyworld-static/object_accuracy"
    assert row_key("`task_mean` (mean key frames)") == "task_mean"
    assert row_key("keyworld/keyframe_psnr (dB)") == "keyworld/keyframe_psnr"


def test_refreshing_rewrites_each_number_at_its_decimals_and_the_check_then_passes(tmp_path):
    """``kw docs-numbers``: a page quoting old numbers is rewritten from the metrics; text around them stays."""
    (tmp_path / "metrics").mkdir()
    metrics = {
        "keyworld/psnr": 17.3049,
        "keyworld/ssim": 0.71234,
        "keyworld-static/psnr/difference": 0.05,
        "keyworld-static/psnr/low": -0.02,
        "keyworld-static/psnr/high": 0.12,
    }
    (tmp_path / "metrics" / "eval.json").write_text(json.dumps(metrics))
    with pytest.raises(ValueError, match="numbers"):  # a "-" cell that now has a value is left to the author
        refresh_cell("-", "keyworld/psnr", "unused", metrics)
    assert refresh_cell("16.53 / 0.706", "{row}/psnr,{row}/ssim", "keyworld", metrics) == "17.30 / 0.712"
    assert (
        refresh_cell("-0.40 [-0.70, -0.10]", "{row}/ci", "keyworld-static/psnr", metrics)
        == "+0.05 [-0.02, 0.12], not significant"
    )
    assert (
        refresh_cell(
            "+0.05 [-0.02, 0.12], not significant",
            "{row}/ci",
            "keyworld-static/psnr",
            {**metrics, "keyworld-static/psnr/low": 0.01},
        )
        == "+0.05 [0.01, 0.12]"
    )
    lines = [
        "<!-- quotes metrics/eval.json: {row}/psnr,{row}/ssim {row}/ci -->",
        "| row | a | b |",
        "|---|---|---|",
        "| keyworld | 16.53 / 0.706 | - |",
        "| keyworld - static, PSNR | - | -0.40 [-0.70, -0.10] |",
    ]
    page = tmp_path / "page.md"
    page.write_text("\n".join(lines) + "\n")
    assert refresh_page(page, tmp_path) == 2
    text = page.read_text()
    assert "| keyworld | 17.30 / 0.712 | - |" in text
    assert "| keyworld - static, PSNR | - | +0.05 [-0.02, 0.12], not significant |" in text
    for line, source, specs, rows in quoted(page):
        for row in rows:
            for cell, spec in zip(row[1:], specs):
                check_cell(cell, spec, row_key(row[0]), metrics)


def test_the_readme_opens_with_the_conclusion_the_metrics_give():
    """The README's findings are the report's, from the committed metrics (``kw docs-numbers`` writes them)."""
    from kw.tools.docs_numbers import conclusion_block, conclusion_text

    lines = (REPO / "README.md").read_text().splitlines()
    block = conclusion_block(lines)
    assert block is not None, "no conclusion markers in README.md"
    written = "\n".join(lines[block[0] + 1 : block[1]]) + "\n"
    assert written == conclusion_text(REPO)
    assert 3 <= written.count("\n- **") + written.startswith("- **") <= 5
    assert block[0] < next(i for i, line in enumerate(lines) if line.startswith("## Results at a glance")) + 40


def test_a_stale_conclusion_is_rewritten(tmp_path):
    """The check can fail: a README whose findings differ from the metrics' is refreshed (and so was stale)."""
    from kw.tools.docs_numbers import CONCLUSION, refresh_page

    (tmp_path / "metrics").mkdir()
    for name in ("eval.json", "claims.json"):
        (tmp_path / "metrics" / name).write_text((REPO / "metrics" / name).read_text())
    page = tmp_path / "README.md"
    page.write_text(f"# x\n{CONCLUSION[0]}\n- **Stale.** 23 of 27.\n{CONCLUSION[1]}\n")
    assert refresh_page(page, tmp_path) == 1 and "Stale" not in page.read_text()
    assert refresh_page(page, tmp_path) == 0
