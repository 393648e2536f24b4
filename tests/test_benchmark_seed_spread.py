"""benchmarks/seed_spread.py: which experiments count as seeds of the committed run, and their spread."""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "seed_spread.py"
spec = importlib.util.spec_from_file_location("seed_spread", SCRIPT)
seed_spread = importlib.util.module_from_spec(spec)
spec.loader.exec_module(seed_spread)


def _metrics(heldin: float, spatial: float) -> dict:
    out = {}
    for suite, acc in (("libero_90_heldin", heldin), ("libero_spatial", spatial), ("libero_90_val", 0.0)):
        out.update(
            {
                f"keyworld/{suite}/object_accuracy": acc,
                f"keyworld/{suite}/placement_accuracy": acc / 2,
                f"keyworld/{suite}/psnr": 17.0,
                f"static/{suite}/psnr": 16.5,
            }
        )
    return out


def _rev(name, seed, metrics, lr=1e-3):
    params = {"train_generator": {"loop": {"seed": seed, "lr": lr}}}
    return {
        "rev": name * 8,
        "name": name,
        "data": {"params": {"params.yaml": {"data": params}}, "metrics": {"metrics/eval.json": {"data": metrics}}},
    }


def test_only_runs_that_differ_in_the_seed_alone_are_counted_once_per_seed():
    base = _rev("main", 0, _metrics(0.2, 0.0))
    base["experiments"] = [
        {"revs": [_rev("seed1", 1, _metrics(0.4, 0.1))]},
        {"revs": [_rev("lr", 0, _metrics(0.9, 0.9), lr=2e-3)]},  # another design: not a seed
        {"revs": [_rev("again", 1, _metrics(0.0, 0.0))]},  # a second run of seed 1: the first counts
        {"revs": [_rev("seed2", 2, _metrics(0.0, 0.2))], "executor": {"state": "success"}},
        {"revs": [_rev("seed3", 3, _metrics(0.2, 0.0))], "executor": {"state": "running"}},  # baseline's metrics
    ]
    show = [{"rev": "workspace", "data": {}}, base]
    chosen = seed_spread.seed_runs(seed_spread.runs(show))
    assert [name for name, *_ in chosen] == ["main", "seed1", "seed2"]
    result = seed_spread.summarise(chosen, {"libero_90_heldin": 27})
    assert result["seeds"] == [0, 1, 2]
    heldin = result["spread"]["libero_90_heldin"]
    assert heldin["object_accuracy"] == {"min": 0.0, "max": 0.4, "mean": pytest.approx(0.2)}
    assert heldin["psnr_minus_static"]["min"] == pytest.approx(0.5)
    assert result["runs"][1]["suites"]["libero_90_heldin"]["episodes"] == 27


def test_the_results_page_quotes_the_committed_seed_spread():
    """docs/results.md's table under ``<!-- seeds: benchmarks/results/seed_spread.json -->`` has a row per seed of
    the committed result: seen-task and libero_spatial accuracies, and the seen-task PSNR gain over static."""
    import json
    import re

    repo = SCRIPT.parents[1]
    result = json.loads((repo / "benchmarks" / "results" / "seed_spread.json").read_text())
    lines = (repo / "docs" / "results.md").read_text().splitlines()
    start = lines.index("<!-- seeds: benchmarks/results/seed_spread.json -->") + 3  # after the header and rule
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    assert [int(re.match(r"\d+", r[0]).group()) for r in rows] == result["seeds"]
    for row, run in zip(rows, result["runs"]):
        seen, spatial = run["suites"]["libero_90_heldin"], run["suites"]["libero_spatial"]
        expected = [
            seen["object_accuracy"],
            seen["placement_accuracy"],
            spatial["object_accuracy"],
            spatial["placement_accuracy"],
            seen["psnr_minus_static"],
        ]
        assert [float(c) for c in row[1:]] == [round(v, 2) for v in expected], row
