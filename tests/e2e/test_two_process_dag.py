"""The smoke DAG under a 2-process CPU launcher, chosen in params (``dvc exp run -S launch=cpu_2proc``): the trainings
and the rollout start through ``accelerate launch``, ``dvc.lock`` records it, and the run ends where the
single-process run ends. The loop shards each global batch by rank and averages gradients, and the rollout seeds each
episode's noise by its index, so every metric and every logged training loss is the single-process one up to float
rounding (gradients summed in another order: 26 of 168 metrics differ, in the 6th significant digit)."""

from __future__ import annotations

import json

import pytest
import yaml

from conftest import ran
from kw.tools.smoke_copy import make_smoke_copy, run

pytestmark = pytest.mark.e2e
LAUNCHED = ("train_gap", "train_interp", "train_vae", "train_generator", "rollout")
TWO_CPU = "accelerate launch --config_file conf/accelerate/cpu_2proc.yaml --num_processes 2 stages/"


def flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        out.update(flat(value, f"{prefix}{key}/") if isinstance(value, dict) else {prefix + key: value})
    return out


def close(a, b, rel: float = 1e-4) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and abs(a - b) <= rel * max(1.0, abs(a)))


def test_two_cpu_processes_run_the_dag_from_params(smoke_repo, tmp_path):
    one = smoke_repo.parent / "snapshot"  # the session's single-process run
    repo = make_smoke_copy(smoke_repo, tmp_path / "repo")
    proc = run(["dvc", "exp", "run", "-S", "launch=cpu_2proc"], repo)
    assert set(LAUNCHED) <= ran(proc), proc.stdout

    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    for stage in LAUNCHED:
        assert lock[stage]["cmd"].startswith(TWO_CPU + stage), lock[stage]["cmd"]
    assert lock["evaluate"]["cmd"].startswith("python stages/evaluate.py")
    for model in ("gap", "interp", "vae", "generator"):
        assert (repo / "models" / model / "meta.json").is_file(), model

    metrics, expected = (flat(json.loads((root / "metrics" / "eval.json").read_text())) for root in (repo, one))
    assert metrics.keys() == expected.keys()
    off = {k: (expected[k], metrics[k]) for k in expected if not close(expected[k], metrics[k])}
    assert off == {}, off
    for stage in ("train_gap", "train_interp", "train_vae", "train_generator"):
        logged, single = (json.loads((root / "dvclive" / stage / "metrics.json").read_text()) for root in (repo, one))
        assert logged["step"] == single["step"] and close(logged["loss"], single["loss"]), (stage, logged, single)

    again = run(["dvc", "exp", "run", "-S", "launch=cpu_2proc"], repo)  # the lock (and run cache) hold it
    assert ran(again) == set(), again.stdout
