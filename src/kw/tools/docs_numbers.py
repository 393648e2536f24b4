"""The README's and ``docs/``' tables that quote the committed metrics, refreshed from them (``kw docs-numbers``).

A quoting table sits under a ``<!-- quotes FILE: COLUMNS -->`` comment (``FILE`` one of ``metrics/*.json``).
``COLUMNS`` has one entry per table column after the first; an entry is comma-separated metric keys, one per number
in the cell (``16.01 / 0.681 / 0.00``). ``{row}`` is the row's own key (:func:`row_key`). A key ending ``/ci`` is a
claim, ``difference [low, high]``, whose cell says ``not significant`` exactly when the interval holds 0. A cell
is ``-`` when the file has no such metric. ``tests/test_docs_numbers.py`` checks every such cell; this module
rewrites them after a new run, each number at the decimals it is written with, so prose around them is all that
is left to reread.

A page's conclusion sits between ``<!-- conclusion (kw docs-numbers) -->`` and ``<!-- /conclusion -->``: the
findings :mod:`kw.report.conclusion` states from ``metrics/eval.json`` and ``metrics/claims.json``, as a Markdown
list; the report page shows the same findings.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Iterator, List, Optional, Tuple

MARKER = re.compile(r"<!-- quotes (metrics/[\w.]+): (.+?) -->")
NUMBER = re.compile(r"[+-]?\d+\.\d+")
NOT_SIGNIFICANT = ", not significant"
CONCLUSION = ("<!-- conclusion (kw docs-numbers) -->", "<!-- /conclusion -->")


def conclusion_block(lines: List[str]) -> Optional[Tuple[int, int]]:
    """``(start, end)`` line indices of a page's conclusion markers, or None when it has none."""
    starts = [i for i, line in enumerate(lines) if line.strip() == CONCLUSION[0]]
    if not starts:
        return None
    end = next((j for j in range(starts[0] + 1, len(lines)) if lines[j].strip() == CONCLUSION[1]), None)
    if end is None:
        raise ValueError(f"{CONCLUSION[0]} without {CONCLUSION[1]}")
    return starts[0], end


def conclusion_text(repo: Path) -> str:
    """The Markdown findings of ``repo``'s committed metrics (:mod:`kw.report.conclusion`)."""
    from kw.report.conclusion import as_markdown, conclusion

    metrics, claims = (json.loads((repo / "metrics" / name).read_text()) for name in ("eval.json", "claims.json"))
    return as_markdown(conclusion(metrics, claims))


def row_key(cell: str) -> str:
    """A row's key from its first cell: up to `` (``, lower-case, ``" - "`` -> ``-``, ``", "`` -> ``/``, spaces ->
    ``_`` (``keyworld - static, object accuracy`` -> ``keyworld-static/object_accuracy``)."""
    text = cell.strip().strip("`*").split(" (")[0].lower()
    return text.replace(" - ", "-").replace(", ", "/").replace(" ", "_").replace("`", "")


def quoted_tables(lines: List[str]) -> Iterator[Tuple[int, str, List[str], List[int]]]:
    """``(marker line index, metrics file, column specs, indices of the table's body lines)`` per quoting table."""
    for i, line in enumerate(lines):
        match = MARKER.search(line)
        if not match:
            continue
        body = []
        for j in range(i + 3, len(lines)):  # after the marker, the header and the |---| line
            if not lines[j].startswith("|"):
                break
            body.append(j)
        yield i, match.group(1), match.group(2).split(), body


def cells(line: str) -> List[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def expected(spec: str, row: str, metrics: dict) -> List[Tuple[str, List[Optional[float]]]]:
    """``[(key, values)]`` a cell quotes: one value per plain key, three (difference, low, high) per ``/ci`` key."""
    out = []
    for key in (k.replace("{row}", row) for k in spec.split(",")):
        parts = [f"{key[:-3]}/{p}" for p in ("difference", "low", "high")] if key.endswith("/ci") else [key]
        out.append((key, [metrics.get(p) for p in parts]))
    return out


def refresh_cell(cell: str, spec: str, row: str, metrics: dict) -> str:
    """``cell`` with its numbers replaced by the metrics' values at the same decimals (a claim's difference
    signed), ``not significant`` added or dropped, ``-`` where the metrics have none. ValueError when the cell's
    numbers cannot be matched to its keys (a cell that was ``-`` and now has values must be written by hand)."""
    wanted = expected(spec, row, metrics)
    flat = [v for _, values in wanted for v in values]
    if all(v is None for v in flat):
        return "-"
    numbers = list(NUMBER.finditer(cell))
    if len(numbers) != len(flat) or None in flat:
        raise ValueError(f"{row}: cell {cell!r} holds {len(numbers)} numbers for {spec} ({flat})")
    signed, offset = set(), 0  # the positions of the claims' differences
    for key, values in wanted:
        if key.endswith("/ci"):
            signed.add(offset)
        offset += len(values)
    pieces, last = [], 0
    for n, (match, value) in enumerate(zip(numbers, flat)):
        decimals = len(match.group().split(".")[1])
        pieces += [cell[last : match.start()], f"{value:+.{decimals}f}" if n in signed else f"{value:.{decimals}f}"]
        last = match.end()
    text = ("".join(pieces) + cell[last:]).replace(NOT_SIGNIFICANT, "")
    claims = [values for key, values in wanted if key.endswith("/ci")]
    if any(low <= 0 <= high for _, low, high in claims):
        text += NOT_SIGNIFICANT
    return text


def refresh_page(page: Path, repo: Path) -> int:
    """Rewrite every quoting table of ``page`` from ``repo``'s metrics files; returns the number of cells changed."""
    lines = page.read_text().splitlines()
    changed = 0
    for _, source, specs, body in list(quoted_tables(lines)):
        metrics = json.loads((repo / source).read_text())
        for j in body:
            row = cells(lines[j])
            if len(row) != len(specs) + 1:
                raise ValueError(f"{page}:{j + 1}: {len(row) - 1} columns under a marker naming {len(specs)}")
            new = [row[0]] + [refresh_cell(c, s, row_key(row[0]), metrics) for c, s in zip(row[1:], specs)]
            changed += sum(a != b for a, b in zip(row, new))
            lines[j] = "| " + " | ".join(new) + " |"
    block = conclusion_block(lines)
    if block:
        new = conclusion_text(repo).rstrip("\n").split("\n")
        if lines[block[0] + 1 : block[1]] != new:
            lines[block[0] + 1 : block[1]] = new
            changed += 1
    if changed:
        page.write_text("\n".join(lines) + "\n")
    return changed


def pages(repo: Path) -> List[Path]:
    """The pages that may quote metrics: the README and every ``docs/*.md``."""
    return sorted([repo / "README.md", *(repo / "docs").glob("*.md")])
