"""`data.source=lerobot`: prepare and keyframes run under DVC on LeRobot datasets (v3.0, AV1 videos) that the project
writes from its own LIBERO-schema files; the root is an external dependency, the column mapping a param of prepare,
and LeRobot's missing joint angles are a one-line error of the key-frame stage until state_keys leave them out. The
README's LeRobot example runs as written there (its root replaced, at smoke size)."""

from __future__ import annotations

import json

import pytest
import yaml

from conftest import REPO, ran
from documented import commands
from kw.simulation import procedural
from kw.simulation.config import SimulateConfig
from kw.tools.smoke_copy import make_smoke_copy, run
from lerobot_writer import write_v30_video

pytestmark = pytest.mark.e2e


def test_prepare_and_keyframes_run_on_a_lerobot_root(tmp_path):
    raw = tmp_path / "raw"
    procedural.generate(
        raw,
        SimulateConfig(
            backend="procedural", train_tasks=2, eval_tasks=1, demos_per_task=2, eval_demos_per_task=2, image_size=64
        ),
    )
    root = tmp_path / "lerobot"
    for suite in ("libero_90", "libero_object"):
        write_v30_video(raw, suite, root / suite)
    repo = make_smoke_copy(REPO, tmp_path / "repo")
    args = [
        "dvc",
        "exp",
        "run",
        "-S",
        "profile=smoke",
        "-S",
        "data.source=lerobot",
        "-S",
        f"data.lerobot_root={root}",
        "-S",
        "prepare.flip=none",
        "-S",
        "prepare.eval_suites=[libero_object]",
    ]

    failed = run(args + ["keyframes"], repo, check=False)
    assert failed.returncode != 0 and ran(failed) == {"prepare", "keyframes"}
    assert (
        "keyframes.state_keys ['joint_states'] not in the prepared states ['ee_ori', 'ee_pos', "
        "'gripper_states']" in failed.stdout + failed.stderr
    )

    # the README's example as written there (its root replaced), at smoke size
    (readme,) = [
        words
        for page, words in commands("dvc", ("exp", "run"))
        if page == "README.md" and "data.source=lerobot" in words
    ]
    as_written = [f"data.lerobot_root={root}" if w.startswith("data.lerobot_root=") else w for w in readme]
    proc = run(as_written + ["-S", "profile=smoke", "-S", "prepare.eval_suites=[libero_object]", "keyframes"], repo)
    assert ran(proc) == {"keyframes"}, proc.stdout  # prepare's output was kept from the first run
    meta = json.loads((repo / "data" / "prepared" / "meta.json").read_text())
    assert meta["counts"]["episodes_out"] == 2 * 2 + 2 and meta["params"]["flip"] == "none"
    assert meta["params"]["lerobot"]["cameras"]["agentview_rgb"] == "observation.images.image"
    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    assert [d["path"] for d in lock["prepare"]["deps"] if not d["path"].startswith(("src/", "stages/"))] == [str(root)]
    assert lock["prepare"]["params"]["params.yaml"]["data.source"] == "lerobot"
    assert lock["prepare"]["params"]["params.yaml"]["data.lerobot"]["states"]["ee_pos"] == "observation.state[0:3]"
    status = run(["dvc", "status", "prepare", "keyframes"], repo).stdout
    assert status.strip().endswith("up to date."), status
