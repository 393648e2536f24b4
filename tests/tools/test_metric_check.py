"""The CI metric check's rules on literal diffs (the dvc-backed path runs in tests/e2e)."""

import pytest

from kw.errors import InputError
from kw.tools.metric_check import Rule, compare, load_rules

RULES = [Rule("time_*", "equal", float("inf")), Rule("*psnr", "higher", 0.5), Rule("*gap_rmse", "lower", 1.0),
         Rule("episodes", "equal", 0.0)]


def _status(diff):
    return {f.metric: f.status for f in compare(diff, RULES)}


def test_directions_and_tolerances():
    assert _status({"keyworld/psnr": {"old": 20.0, "new": 19.6}}) == {"keyworld/psnr": "ok"}
    assert _status({"keyworld/psnr": {"old": 20.0, "new": 19.4}}) == {"keyworld/psnr": "regression"}
    assert _status({"keyworld/psnr": {"old": 20.0, "new": 21.0}}) == {"keyworld/psnr": "improved"}
    assert _status({"gap_rmse": {"old": 3.0, "new": 4.5}}) == {"gap_rmse": "regression"}
    assert _status({"gap_rmse": {"old": 3.0, "new": 1.5}}) == {"gap_rmse": "improved"}
    assert _status({"episodes": {"old": 4, "new": 5}}) == {"episodes": "regression"}
    assert _status({"time_total": {"old": 1.0, "new": 100.0}}) == {"time_total": "ok"}


def test_missing_and_unmatched_metrics():
    assert _status({"oracle/psnr": {"old": 20.0, "new": None}}) == {"oracle/psnr": "missing"}
    assert _status({"something_new": {"old": None, "new": 1.0}}) == {"something_new": "unchecked"}
    assert _status({"no_rule_for_it": {"old": 1.0, "new": None}}) == {"no_rule_for_it": "missing"}


def test_rules_file_is_validated(tmp_path):
    bad = tmp_path / "rules.yaml"
    bad.write_text("rules:\n  - {metric: '*psnr', direction: up, tolerance: 1}\n")
    with pytest.raises(InputError, match="direction='up'"):
        load_rules(bad)
    from conftest import REPO
    rules = load_rules(REPO / "ci" / "metric_rules.yaml")
    assert any(r.pattern == "*psnr" and r.direction == "higher" for r in rules)
