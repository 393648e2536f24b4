"""The rollout stage under `accelerate launch` with 2 CPU processes: episodes are split between the processes, each
writes its part file, the main one merges them, and the result is the single-process rollout's (each episode's
noise is seeded by its index, not by its process or batch)."""

from __future__ import annotations

import sys

import h5py
import numpy as np
import pytest

from conftest import REPO
from kw.tools.smoke_copy import run

pytestmark = pytest.mark.e2e


def test_two_processes_roll_out_what_one_does(smoke_repo, tmp_path):
    run(["dvc", "repro", "rollout"], smoke_repo)  # the workspace's rollout matches its models
    launch = [
        sys.executable,
        "-m",
        "accelerate.commands.launch",
        "--config_file",
        str(REPO / "conf" / "accelerate" / "cpu_2proc.yaml"),
    ]
    run(
        launch
        + [
            "stages/rollout.py",
            "data/prepared",
            "data/keyframes",
            "models/vae",
            "models/generator",
            "models/gap",
            "models/interp",
            str(tmp_path / "rollout"),
        ],
        smoke_repo,
    )
    with h5py.File(smoke_repo / "data/rollout/rollout.h5") as one, h5py.File(tmp_path / "rollout/rollout.h5") as two:
        assert one.keys() == two.keys()
        assert np.array_equal(one["episode"][()], two["episode"][()])
        for key in one:
            if key.startswith("time_"):
                assert np.all(np.isfinite(two[key][()]) | np.isnan(one[key][()]))
            elif one[key].dtype == np.uint8:  # videos: batched float kernels may round a pixel differently
                diff = np.abs(one[key][()].astype(int) - two[key][()].astype(int))
                assert diff.mean() < 0.05 and diff.max() <= 2, (key, diff.mean(), diff.max())
            else:
                assert np.array_equal(one[key][()], two[key][()]), key
    assert list((smoke_repo / "checkpoints/rollout").iterdir()) == []  # merged parts are removed
