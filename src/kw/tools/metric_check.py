"""CI metric regression check: a run's metrics against a committed baseline, through ``dvc metrics diff --json``.

Rules (``.ci/metric_rules.yaml``) give, per metric-name pattern (``fnmatch``; the first match wins), a direction
(``higher`` or ``lower`` is better, or ``equal``), a finite absolute tolerance and optionally the ``range`` the
metric can take (``[0, 1]`` for an accuracy). A metric regresses when it moves the wrong way by more than its
tolerance; a metric present in the baseline but missing from the run fails too. Every rule must be able to fail:
one that cannot at its baseline (an accuracy of 0 that must not fall by more than 0.26) is reported as
``unfailable`` and fails the check, so a check that guards nothing is never mistaken for one that passes.
Patterns under ``ignore`` (timings) are not checked; metrics no rule matches are reported, not checked.

How the diff is made: in a git + DVC working copy holding the new metrics file, a commit equal to HEAD but with
the baseline in that file's place is written with git plumbing (no branch, working tree or index touched), and
``dvc metrics diff --json <that commit>`` compares the workspace against it, as a user compares two runs.
"""

from __future__ import annotations

import fnmatch
import json
import math
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import yaml

from kw.errors import InputError

DIRECTIONS = ("higher", "lower", "equal")


@dataclass
class Rule:
    pattern: str
    direction: str
    tolerance: float
    low: float = -math.inf  # the range the metric can take
    high: float = math.inf

    def can_fail(self, baseline: float) -> bool:
        """Whether some value in the metric's range would fail this rule, given ``baseline``."""
        if self.direction == "higher":
            return baseline - self.tolerance > self.low
        if self.direction == "lower":
            return baseline + self.tolerance < self.high
        return baseline - self.tolerance > self.low or baseline + self.tolerance < self.high


@dataclass
class Finding:
    metric: str
    old: Optional[float]
    new: Optional[float]
    status: str  # ok | regression | missing | unfailable | unchecked | ignored | improved

    def line(self) -> str:
        return f"{self.status:>10}  {self.metric}: {self.old} -> {self.new}"


FAILING = ("regression", "missing", "unfailable")


def load_rules(path: str | Path) -> Tuple[List[Rule], List[str]]:
    """The rules and the ignored patterns of a rules file."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    rules = []
    for i, item in enumerate(data.get("rules", [])):
        try:
            low, high = item.get("range", [-math.inf, math.inf])
            rule = Rule(
                str(item["metric"]), str(item["direction"]), float(item.get("tolerance", 0.0)), float(low), float(high)
            )
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(
                f"{path}: rules[{i}]: needs metric, direction, tolerance[, range: [low, high]] ({err})"
            ) from None
        if rule.direction not in DIRECTIONS or not 0 <= rule.tolerance < math.inf:
            raise InputError(
                f"{path}: rules[{i}]: direction={rule.direction!r} tolerance={rule.tolerance}: "
                f"expected one of {DIRECTIONS} and a finite tolerance >= 0 (list metrics that are "
                "never checked under `ignore`)"
            )
        rules.append(rule)
    return rules, [str(p) for p in data.get("ignore", [])]


def compare(diff: Dict[str, dict], rules: List[Rule], ignore: Sequence[str] = ()) -> List[Finding]:
    """``diff``: ``{metric: {"old": x, "new": y}}`` (one file's part of ``dvc metrics diff --json``)."""
    findings = []
    for metric in sorted(diff):
        old, new = diff[metric].get("old"), diff[metric].get("new")
        rule = next((r for r in rules if fnmatch.fnmatchcase(metric, r.pattern)), None)
        if new is None:  # in the baseline, gone from the run: always a failure, whatever the rules
            findings.append(Finding(metric, old, new, "missing" if old is not None else "ok"))
        elif any(fnmatch.fnmatchcase(metric, p) for p in ignore):
            findings.append(Finding(metric, old, new, "ignored"))
        elif rule is not None and old is not None and not rule.can_fail(float(old)):
            findings.append(Finding(metric, old, new, "unfailable"))
        elif rule is None:
            findings.append(Finding(metric, old, new, "unchecked"))
        elif old is None:
            findings.append(Finding(metric, old, new, "unchecked"))
        else:
            change = float(new) - float(old)
            worse = {"higher": -change, "lower": change, "equal": abs(change)}[rule.direction]
            better = rule.direction != "equal" and worse < -rule.tolerance
            findings.append(
                Finding(metric, old, new, "regression" if worse > rule.tolerance else ("improved" if better else "ok"))
            )
    return findings


def _git(repo: Path, *args: str, env: Optional[dict] = None) -> str:
    import os

    full = {
        **os.environ,
        "GIT_AUTHOR_NAME": "kw-ci",
        "GIT_AUTHOR_EMAIL": "ci@kw",
        "GIT_COMMITTER_NAME": "kw-ci",
        "GIT_COMMITTER_EMAIL": "ci@kw",
        **(env or {}),
    }
    return subprocess.run(["git", *args], cwd=repo, env=full, check=True, capture_output=True, text=True).stdout


def baseline_commit(repo: Path, metrics_file: str, baseline: str | Path) -> str:
    """A commit (on no branch) equal to HEAD but with ``metrics_file`` holding ``baseline``; built with git's
    plumbing on a temporary index, so the working tree, the index and every branch stay untouched."""
    blob = _git(repo, "hash-object", "-w", str(Path(baseline).resolve())).strip()
    with tempfile.TemporaryDirectory() as tmp:
        env = {"GIT_INDEX_FILE": str(Path(tmp) / "index")}
        _git(repo, "read-tree", "HEAD", env=env)
        _git(repo, "update-index", "--add", "--cacheinfo", f"100644,{blob},{metrics_file}", env=env)
        tree = _git(repo, "write-tree", env=env).strip()
    return _git(repo, "commit-tree", tree, "-p", "HEAD", "-m", "metric baseline").strip()


def dvc_diff(repo: str | Path, metrics_file: str, baseline: str | Path, dvc: str = "dvc") -> Dict[str, dict]:
    """``dvc metrics diff --json`` of ``repo``'s workspace ``metrics_file`` against ``baseline``."""
    repo = Path(repo)
    if not (repo / metrics_file).is_file():
        raise InputError(f"{repo / metrics_file}: metrics file not found (did the run finish?)")
    if not Path(baseline).is_file():
        raise InputError(f"{baseline}: baseline metrics file not found")
    base = baseline_commit(repo, metrics_file, baseline)
    out = subprocess.run(
        [dvc, "metrics", "diff", "--json", "--all", base], cwd=repo, check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out or "{}").get(metrics_file, {})


def check(
    repo: str | Path, metrics_file: str, baseline: str | Path, rules_file: str | Path, dvc: str = "dvc"
) -> List[Finding]:
    rules, ignore = load_rules(rules_file)
    return compare(dvc_diff(repo, metrics_file, baseline, dvc), rules, ignore)
