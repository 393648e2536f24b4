"""The CI metric check's rules on literal diffs (the dvc-backed path runs in tests/e2e)."""

import pytest

from kw.errors import InputError
from kw.tools.metric_check import Rule, compare, load_rules

RULES = [
    Rule("*psnr", "higher", 0.5),
    Rule("*gap_rmse", "lower", 1.0),
    Rule("episodes", "equal", 0.0),
    Rule("*accuracy", "higher", 0.26, 0.0, 1.0),
]
IGNORE = ["time_*"]


def _status(diff):
    return {f.metric: f.status for f in compare(diff, RULES, IGNORE)}


def test_directions_and_tolerances():
    assert _status({"keyworld/psnr": {"old": 20.0, "new": 19.6}}) == {"keyworld/psnr": "ok"}
    assert _status({"keyworld/psnr": {"old": 20.0, "new": 19.4}}) == {"keyworld/psnr": "regression"}
    assert _status({"keyworld/psnr": {"old": 20.0, "new": 21.0}}) == {"keyworld/psnr": "improved"}
    assert _status({"gap_rmse": {"old": 3.0, "new": 4.5}}) == {"gap_rmse": "regression"}
    assert _status({"gap_rmse": {"old": 3.0, "new": 1.5}}) == {"gap_rmse": "improved"}
    assert _status({"episodes": {"old": 4, "new": 5}}) == {"episodes": "regression"}
    assert _status({"time_total": {"old": 1.0, "new": 100.0}}) == {"time_total": "ignored"}
    assert _status({"keyworld/object_accuracy": {"old": 0.5, "new": 0.2}}) == {"keyworld/object_accuracy": "regression"}


def test_a_rule_that_cannot_fail_at_its_baseline_fails_the_check():
    # an accuracy of 0 cannot fall by more than 0.26: the rule would guard nothing
    assert _status({"keyworld/object_accuracy": {"old": 0.0, "new": 0.0}}) == {"keyworld/object_accuracy": "unfailable"}
    assert _status({"keyworld/object_accuracy": {"old": 0.3, "new": 0.3}}) == {"keyworld/object_accuracy": "ok"}
    assert Rule("*acc", "equal", 0.26, 0.0, 1.0).can_fail(0.0)
    assert not Rule("*acc", "lower", 0.5, 0.0, 1.0).can_fail(0.6)


def test_every_committed_rule_can_fail_at_the_committed_baseline():
    import json

    from conftest import REPO

    rules, ignore = load_rules(REPO / ".ci" / "metric_rules.yaml")
    baseline = json.loads((REPO / ".ci" / "smoke_baseline.json").read_text())
    diff = {k: {"old": v, "new": v} for k, v in baseline.items()}
    statuses = {f.metric: f.status for f in compare(diff, rules, ignore)}
    assert [m for m, s in statuses.items() if s == "unfailable"] == []
    assert any(s == "ok" for s in statuses.values())


def test_missing_and_unmatched_metrics():
    assert _status({"oracle/psnr": {"old": 20.0, "new": None}}) == {"oracle/psnr": "missing"}
    assert _status({"something_new": {"old": None, "new": 1.0}}) == {"something_new": "unchecked"}
    assert _status({"no_rule_for_it": {"old": 1.0, "new": None}}) == {"no_rule_for_it": "missing"}


def test_rules_file_is_validated(tmp_path):
    bad = tmp_path / "rules.yaml"
    bad.write_text("rules:\n  - {metric: '*psnr', direction: up, tolerance: 1}\n")
    with pytest.raises(InputError, match="direction='up'"):
        load_rules(bad)
    bad.write_text("rules:\n  - {metric: 'time_*', direction: equal, tolerance: .inf}\n")
    with pytest.raises(InputError, match="finite tolerance"):
        load_rules(bad)
    from conftest import REPO

    rules, ignore = load_rules(REPO / ".ci" / "metric_rules.yaml")
    assert any(r.pattern == "*psnr" and r.direction == "higher" for r in rules) and "time_*" in ignore
