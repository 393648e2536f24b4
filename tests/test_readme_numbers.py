"""The README's headline table quotes the committed metrics: every cell must equal metrics/eval.json rounded as
shown (PSNR to 0.01 dB, SSIM to 0.001, accuracy to 0.01; "-" where the run has no such metric), so the front page
cannot drift from the run it describes."""

import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SEEN = "libero_90_heldin"
COLUMNS = [("", "psnr", 2), ("", "ssim", 3), ("", "object_accuracy", 2),
           (f"{SEEN}/", "psnr", 2), (f"{SEEN}/", "ssim", 3), (f"{SEEN}/", "object_accuracy", 2)]
ROWS = ("keyworld", "retrieval", "task_mean", "vae", "oracle", "static")


def headline_rows() -> dict:
    """``{row: [cells]}`` from the README table whose header starts ``| row | held-out PSNR``."""
    lines = (REPO / "README.md").read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| row | held-out PSNR"))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[re.split(r"[ (]", cells[0].strip("`*"))[0]] = cells[1:]
    return rows


@pytest.mark.parametrize("row", ROWS)
def test_the_headline_table_quotes_metrics_eval_json(row):
    metrics = json.loads((REPO / "metrics" / "eval.json").read_text())
    cells = headline_rows()[row]
    assert len(cells) == len(COLUMNS)
    for cell, (suite, metric, digits) in zip(cells, COLUMNS):
        value = metrics.get(f"{row}/{suite}{metric}")
        assert cell.strip("*") == ("-" if value is None else f"{value:.{digits}f}"), (row, suite, metric)
