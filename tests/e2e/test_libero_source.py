"""`data.source=libero`: the whole smoke DAG on a folder in LIBERO's downloaded layout, with no simulate stage; the
folder is a DVC external dependency (a changed file makes prepare out of date); object accuracy without object
tracks is reported as not available, and the manual check replaces it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import pandas as pd
import pytest
import yaml

from conftest import ALL_STAGES, REPO, SIMULATE, ran
from kw.simulation import procedural
from kw.simulation.config import SimulateConfig
from kw.tools.smoke_copy import make_smoke_copy, run

pytestmark = pytest.mark.e2e


def _strip_object_tracks(path: Path) -> None:
    """What real LIBERO files lack: the simulator's object positions and camera parameters."""
    with h5py.File(path, "a") as f:
        for key in ("cameras", "object_names", "obj_of_interest"):
            del f["data"].attrs[key]
        for demo in f["data"].values():
            del demo["object_positions"]


@pytest.fixture(scope="module")
def libero_root(tmp_path_factory) -> Path:
    """``<tmp>/LIBERO/datasets`` with only ``libero_90/`` and ``libero_object/``: the project's LIBERO-schema files
    (demo numbers with gaps, gzip-compressed image chunks), without object tracks, as LIBERO ships them."""
    generated = tmp_path_factory.mktemp("generated")
    procedural.generate(
        generated,
        SimulateConfig(
            backend="procedural", train_tasks=3, eval_tasks=1, demos_per_task=3, eval_demos_per_task=3, image_size=64
        ),
    )
    root = tmp_path_factory.mktemp("LIBERO") / "datasets"
    for suite in ("libero_90", "libero_object"):
        shutil.copytree(generated / suite, root / suite)
        for path in (root / suite).glob("*_demo.hdf5"):
            _strip_object_tracks(path)
    sample = next((root / "libero_object").glob("*_demo.hdf5"))
    with h5py.File(sample, "r") as f:
        numbers = sorted(int(k.split("_")[1]) for k in f["data"])
        assert numbers != list(range(len(numbers)))  # a gap in the demo numbers
        assert f["data"][f"demo_{numbers[0]}"]["obs/agentview_rgb"].compression == "gzip"
    return root


@pytest.fixture(scope="module")
def libero_run(libero_root, tmp_path_factory):
    repo = make_smoke_copy(REPO, tmp_path_factory.mktemp("repo"))
    proc = run(
        [
            "dvc",
            "exp",
            "run",
            "-S",
            "profile=smoke",
            "-S",
            "data.source=libero",
            "-S",
            f"data.libero_root={libero_root}",
            "-S",
            "prepare.eval_suites=[libero_object]",
        ],
        repo,
    )
    return repo, proc


def test_the_whole_dag_runs_on_libero_without_simulate(libero_run, libero_root):
    repo, proc = libero_run
    assert ran(proc) == ALL_STAGES - {SIMULATE}, proc.stdout
    assert not (repo / "data" / "raw").exists()
    assert run(["dvc", "status"], repo).stdout.strip().endswith("up to date.")
    meta = json.loads((repo / "data" / "prepared" / "meta.json").read_text())
    assert meta["splits"] == {"train": ["libero_90"], "eval": ["libero_object"]}
    assert meta["counts"]["episodes_out"] == 3 * 3 + 3
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    assert [d["path"] for d in lock["prepare"]["deps"] if not d["path"].startswith(("src/", "stages/"))] == [
        str(libero_root)
    ]  # the external dependency, hashed in place
    metrics = json.loads((repo / "metrics" / "eval.json").read_text())
    assert "keyworld/libero_object/psnr" in metrics and not any("object_accuracy" in k for k in metrics)
    summary = (repo / "reports" / "evaluate" / "summary.md").read_text()
    assert "Object-level and placement accuracy: not available" in summary and "kw manual-check export" in summary
    assert (repo / "reports" / "index.html").is_file()


def test_a_changed_file_in_the_root_makes_prepare_out_of_date(libero_run, libero_root):
    repo, _ = libero_run
    path = next((libero_root / "libero_object").glob("*_demo.hdf5"))
    original = path.read_bytes()
    try:
        with h5py.File(path, "a") as f:
            f["data"].attrs["note"] = "re-downloaded"
        status = run(["dvc", "status", "--json"], repo).stdout
        stale = set(json.loads(status))
        assert {"prepare", "evaluate"} <= stale and SIMULATE not in stale, status
    finally:
        path.write_bytes(original)
    assert run(["dvc", "status"], repo).stdout.strip().endswith("up to date.")


def test_object_accuracy_by_hand(libero_run, tmp_path):
    repo, _ = libero_run
    out = tmp_path / "manual_check"
    run(["kw", "manual-check", "export", "--per-suite", "2", "--output", str(out)], repo)
    labels = pd.read_csv(out / "labels.csv", keep_default_na=False)
    assert list(labels["suite"]) == ["libero_90_heldin"] * 2 + ["libero_object"] * 2  # seen tasks, then held out
    assert set(labels["correct_object"]) == {""}
    assert all((out / name).is_file() for name in labels["video"]) and (out / "export.json").is_file()
    empty = run(["kw", "manual-check", "score", str(out / "labels.csv")], repo, check=False)
    assert empty.returncode == 2 and "line 2 (episode" in empty.stderr and "correct_object is empty" in empty.stderr
    labels["correct_object"] = ["yes", "yes", "yes", "no"]
    labels.to_csv(out / "labels.csv", index=False)
    run(["kw", "manual-check", "score", str(out / "labels.csv")], repo)
    scores = json.loads((repo / "metrics" / "manual_check.json").read_text())
    assert scores == {
        "episodes": 2,
        "keyworld/object_accuracy": 0.5,
        "keyworld/libero_object/object_accuracy": 0.5,
        "keyworld/libero_90_heldin/object_accuracy": 1.0,
    }  # overall: the held-out suite alone
    again = run(["kw", "manual-check", "export", "--output", str(out)], repo, check=False)
    assert again.returncode == 2 and "already exists" in again.stderr  # a filled sheet is never overwritten
