"""End to end: the real `dvc repro` / `dvc exp run` on the smoke profile, in a temporary copy of the repo."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
import torch
import pytest
import yaml

from kw.data.prepared_split import PreparedDataset
from kw.tools.smoke_copy import run
from conftest import ARTIFACTS, DOWNSTREAM, REPO, SIMULATE, TRAINING, open_in_chromium, ran as _ran

pytestmark = pytest.mark.e2e


def _run(args, cwd, check=True):
    return run(args, cwd, check)


PER_BUDGET = TRAINING - {"train_vae"} | DOWNSTREAM  # the VAE is trained once, whatever the key-frame budget


def test_repro_builds_the_data(smoke_repo):
    params = yaml.safe_load((smoke_repo / "params.yaml").read_text())
    assert params["profile"] == "smoke"
    assert (smoke_repo / "dvc.lock").is_file()
    meta = yaml.safe_load((smoke_repo / "data" / "prepared" / "meta.json").read_text())
    assert meta["counts"]["episodes_out"] == meta["counts"]["episodes_in"] > 0
    assert sorted(p.name for p in (smoke_repo / "data" / "prepared").iterdir()) == ["eval.h5", "meta.json", "train.h5"]
    figures = sorted(p.name for p in (smoke_repo / "reports" / "keyframes").iterdir())
    assert "train_0_frames.png" in figures and "eval_0_trajectory.png" in figures
    for model, weights in (
        ("vae", "vae/diffusion_pytorch_model.safetensors"),
        ("gap", "model.safetensors"),
        ("interp", "model.safetensors"),
        ("generator", "transformer/diffusion_pytorch_model.safetensors"),
    ):
        folder = smoke_repo / "models" / model
        assert (folder / weights).is_file() and (folder / "loss.png").is_file(), model
        meta = yaml.safe_load((folder / "meta.json").read_text())
        run = yaml.safe_load((smoke_repo / "checkpoints" / f"train_{model}" / "run.json").read_text())
        assert meta["steps"] == run["steps"] == params[f"train_{model}"]["loop"]["steps"] and run["resumed_from"] == 0
        live = smoke_repo / "dvclive" / f"train_{model}"  # DVCLive: every step's loss and learning rate
        assert len((live / "plots" / "metrics" / "loss.tsv").read_text().splitlines()) == 1 + meta["steps"]
        assert json.loads((live / "metrics.json").read_text())["step"] == meta["steps"]
    metrics = json.loads((smoke_repo / "metrics" / "eval.json").read_text())
    suites = params["prepare"]["eval_suites"]
    for row in ("keyworld", "vae", "oracle", "static"):
        for suite in suites:
            assert np.isfinite(metrics[f"{row}/{suite}/psnr"]) and 0 <= metrics[f"{row}/{suite}/ssim"] <= 1
    for key in ("keyframe_psnr", "keyframe_ssim", "first_frame_psnr"):  # where the generator loses quality
        assert np.isfinite(metrics[f"keyworld/{key}"]) and all(f"keyworld/{s}/{key}" in metrics for s in suites)
    assert metrics["judge_gt_correct"] == 1.0  # procedural data: the judge reads every true video right
    with (
        h5py.File(smoke_repo / "data" / "rollout" / "rollout.h5") as ro,
        PreparedDataset(smoke_repo / "data" / "prepared" / "eval.h5") as ds,
    ):  # every video starts as given
        given = np.stack([ds.frames(int(e))[0] for e in ro["episode"][()]])
        assert np.array_equal(ro["keyworld"][:, 0], given) and np.array_equal(ro["vae"][:, 0], given)
        assert not np.array_equal(ro["raw_keyframes"][:, 0], given)  # the generator's own copy is kept apart
    assert all(metrics[f"keyworld/{s}/given_first_frame"] == 1.0 for s in suites)  # ... and the metric says so
    assert metrics["keyframes"] == 17
    timing = json.loads((smoke_repo / "metrics" / "timing.json").read_text())  # measured: a file of their own
    assert all(timing[f"time_{c}"] > 0 for c in ("generate", "gap", "interpolate", "total"))
    assert not [k for k in metrics if "time" in k] and all(k.rpartition("/")[2].startswith("time_") for k in timing)

    # the report a browser opens: every video plays, every image loads (screenshot kept in test-artifacts/)
    state = open_in_chromium(smoke_repo / "reports" / "index.html", ARTIFACTS / "smoke_index.png")
    shown = len(suites) + (1 if params["prepare"]["heldin_demos"] else 0)  # the seen-task suite has its own videos
    assert len(state["videos"]) == shown and len(state["images"]) >= 2, state
    assert all(v["error"] is None and v["ready"] >= 3 and v["duration"] > 80 / 16 - 0.1 for v in state["videos"]), state
    assert all(i["complete"] and i["width"] > 0 for i in state["images"]), state
    assert state["page_width"] <= state["window_width"], state  # no sideways scrolling at 1400 px
    assert (smoke_repo / "reports" / "site" / "teaser.gif").stat().st_size > 0
    claims = json.loads((smoke_repo / "metrics" / "claims.json").read_text())  # each with its interval
    assert {f"keyworld-static/psnr/{p}" for p in ("difference", "low", "high")} <= set(claims)
    inspect = _run(["kw", "inspect", "data/prepared/train.h5"], smoke_repo).stdout
    sim, held = params["simulate"], params["prepare"]["heldin_demos"]
    train = sim["train_tasks"] * (sim["demos_per_task"] - held)  # the held-in demos went to eval.h5
    assert "81 frames at 16 Hz" in inspect and f"({train}, 81, 32, 32, 3)" in inspect


def test_exp_show_has_the_training_losses_from_dvclive(smoke_repo):
    shown = json.loads(_run(["dvc", "exp", "show", "--json"], smoke_repo).stdout)
    workspace = next(r for r in shown if r["rev"] == "workspace")
    metrics = workspace["data"]["metrics"]
    for stage in ("train_vae", "train_gap", "train_interp", "train_generator"):
        live = metrics[f"dvclive/{stage}/metrics.json"]["data"]
        assert np.isfinite(live["loss"]) and live["lr"] > 0 and live["step"] > 0, (stage, live)
    plots = json.loads(_run(["dvc", "plots", "show", "--json", "--split"], smoke_repo).stdout)
    assert {
        f"dvclive/train_{m}/plots/metrics/{c}.tsv"
        for m in ("vae", "gap", "interp", "generator")
        for c in ("loss", "lr")
    } <= set(plots["data"]), list(plots["data"])


def test_second_repro_runs_nothing(smoke_repo):
    again = _run(["dvc", "repro"], smoke_repo)
    assert _ran(again) == set()
    assert _run(["dvc", "status"], smoke_repo).stdout.strip().endswith("up to date.")


def test_metric_check_passes_on_itself_and_fails_on_a_planted_regression(smoke_repo, tmp_path):
    current = json.loads((smoke_repo / "metrics" / "eval.json").read_text())
    rules = REPO / ".ci" / "metric_rules.yaml"
    status = _run(["git", "status", "--porcelain"], smoke_repo).stdout

    def check(baseline: dict):
        path = tmp_path / "baseline.json"
        path.write_text(json.dumps(baseline))
        return _run(
            ["kw", "check-metrics", "--repo", str(smoke_repo), "--baseline", str(path), "--rules", str(rules)],
            smoke_repo,
            check=False,
        )

    same = check(current)
    assert same.returncode == 0 and "0 regressions" in same.stdout, same.stdout + same.stderr
    planted = check({**current, "keyworld/psnr": current["keyworld/psnr"] + 5.0})
    assert planted.returncode == 1 and "regression  keyworld/psnr" in planted.stdout
    missing = check({**current, "oracle/placement_accuracy_extra": 1.0})
    assert missing.returncode == 1 and "missing  oracle/placement_accuracy_extra" in missing.stdout
    assert _run(["git", "status", "--porcelain"], smoke_repo).stdout == status  # the working copy is untouched


def test_exp_run_reruns_only_what_a_param_invalidates(smoke_repo):
    _run(["git", "add", "-A"], smoke_repo)
    _run(["git", "commit", "-qm", "lock"], smoke_repo)
    ratio = _run(["dvc", "exp", "run", "-S", "keyframe_ratio=0.1"], smoke_repo)
    assert _ran(ratio) == {"keyframes"} | PER_BUDGET  # not simulate, prepare or train_vae
    assert yaml.safe_load((smoke_repo / "params.yaml").read_text())["keyframe_ratio"] == 0.1
    meta = yaml.safe_load((smoke_repo / "data" / "keyframes" / "meta.json").read_text())
    assert meta["k"] == 9 and meta["splits"]["train"]["mean_gap"] == 10.0
    diff = json.loads(_run(["dvc", "metrics", "diff", "--json"], smoke_repo).stdout)["metrics/eval.json"]
    assert diff["keyframes"]["old"] == 17 and diff["keyframes"]["new"] == 9  # `dvc metrics diff` shows the change
    f2f = _run(["dvc", "exp", "run", "-S", "keyframe_ratio=1.0"], smoke_repo)  # the frame-to-frame baseline
    assert _ran(f2f) == {"keyframes"} | PER_BUDGET
    metrics = json.loads((smoke_repo / "metrics" / "eval.json").read_text())
    timing = json.loads((smoke_repo / "metrics" / "timing.json").read_text())
    assert metrics["keyframes"] == 81 and timing["time_interpolate"] == 0 and metrics["gap_rmse"] == 0
    assert "unused" in json.loads((smoke_repo / "models" / "interp" / "meta.json").read_text())
    uniform = _run(["dvc", "exp", "run", "-S", "keyframes.selection=uniform"], smoke_repo)
    assert _ran(uniform) == {"keyframes"} | PER_BUDGET
    metrics = json.loads((smoke_repo / "metrics" / "eval.json").read_text())
    timing = json.loads((smoke_repo / "metrics" / "timing.json").read_text())
    assert timing["time_gap"] == 0 and metrics["gap_rmse"] == 0  # Uniform's gaps are known: no gap estimator
    assert timing["time_interpolate"] > 0
    # an upstream param: prepare is out of date (and with it everything after it; running it all again would only
    # repeat the smoke run, so the status is asked, not the pipeline run)
    saved = (smoke_repo / "params.yaml").read_bytes()
    try:
        params = yaml.safe_load(saved)
        params["prepare"]["height"] = 16
        (smoke_repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
        status = json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout)
        assert status == {"prepare": [{"changed deps": {"params.yaml": {"prepare": "modified"}}}]}, status
    finally:
        (smoke_repo / "params.yaml").write_bytes(saved)
    assert json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout) == {}


def test_bad_param_fails_in_one_line(smoke_repo, tmp_path):
    work = tmp_path / "w"
    shutil.copytree(smoke_repo / "stages", work / "stages")
    params = yaml.safe_load((smoke_repo / "params.yaml").read_text())
    params["prepare"]["height"] = 30
    (work / "params.yaml").write_text(yaml.safe_dump(params))
    proc = _run(
        [sys.executable, "stages/prepare.py", str(smoke_repo / "data" / "raw"), "out", "m.json"], work, check=False
    )
    assert proc.returncode == 2
    assert "prepare.height=30" in proc.stderr and "Traceback" not in proc.stderr
    assert not (work / "out").exists()


@pytest.mark.parametrize(
    "edit, changed, untouched",
    [
        ("src/kw/rollout/config.py", {"rollout"}, {SIMULATE, "prepare", "keyframes"} | TRAINING),
        ("src/kw/keyframes/rdp.py", {"keyframes"}, {SIMULATE, "prepare"} | TRAINING | DOWNSTREAM),
    ],
)
def test_a_code_edit_invalidates_only_the_stages_that_import_it(smoke_repo, edit, changed, untouched):
    path = smoke_repo / edit
    original = path.read_bytes()
    try:
        path.write_bytes(original + b"\n# an edit a newcomer might make\n")
        status = json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout)
    finally:
        path.write_bytes(original)
    covering = {edit} | {str(p) for p in Path(edit).parents}
    stale = {
        stage.split(":")[-1]
        for stage, entries in status.items()
        if any(isinstance(e, dict) and covering & set(e.get("changed deps", {})) for e in entries)
    }
    assert changed <= stale, status
    assert not stale & untouched, status
    assert json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout) == {}


def _workspace(repo: Path) -> dict:
    """Every file ``dvc exp run`` in the workspace would rewrite: params, lock, metrics, DVCLive folders and the
    stages' outputs (``reports/paper``, where the variants' results are collected, aside), by content."""
    import hashlib

    files = [repo / "params.yaml", repo / "dvc.lock"] + [
        p
        for top in ("metrics", "dvclive", "data", "models", "reports")
        for p in sorted((repo / top).rglob("*"))
        if p.is_file() and "paper" not in p.relative_to(repo).parts
    ]
    return {str(p.relative_to(repo)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def test_paper_variants_run_on_the_dvc_queue_two_at_once_and_leave_the_workspace_alone(smoke_repo):
    from kw.report.paper_runs import Variant, run_variants

    _run(["dvc", "status"], smoke_repo)
    before = _workspace(smoke_repo)
    assert len(before) > 50 and "models/generator/meta.json" in before
    # the other selection than the workspace's (an earlier test may have left it at uniform with `dvc exp run`)
    selection = yaml.safe_load((smoke_repo / "params.yaml").read_text())["keyframes"]["selection"]
    other = {"rdp": "uniform", "uniform": "rdp"}[selection]
    variants = [Variant("queue-k9", ("keyframe_ratio=0.1",)), Variant("queue-other", (f"keyframes.selection={other}",))]
    assert run_variants(smoke_repo, variants, jobs=2, poll_s=2) == []
    assert _workspace(smoke_repo) == before  # byte for byte: the queue ran in DVC's temporary copies
    assert json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout) == {}
    shown = json.loads(_run(["dvc", "exp", "show", "--json"], smoke_repo).stdout)
    names = {e.get("name") for baseline in shown for e in (baseline.get("experiments") or [])}
    assert {"queue-k9", "queue-other"} <= names, names
    runs = smoke_repo / "reports" / "paper" / "runs"
    assert json.loads((runs / "queue-k9" / "eval.json").read_text())["keyframes"] == 9
    ours = json.loads((smoke_repo / "metrics" / "eval.json").read_text())
    theirs = json.loads((runs / "queue-other" / "eval.json").read_text())
    assert theirs["keyframes"] == ours["keyframes"] and theirs != ours  # same budget, other key frames
    with np.load(runs / "queue-k9" / "videos.npz") as videos:
        assert videos["keyworld"].ndim == 5 and len(videos["episode"]) >= 1
    assert (runs / "queue-k9" / "episodes.csv").read_text().startswith("episode")


def test_a_failed_variant_is_named_with_its_log_and_the_others_finish(smoke_repo, capsys):
    from kw.report.paper_runs import Variant, run_variants

    variants = [Variant("queue-bad", ("rollout.batch_size=0",)), Variant("queue-k9", ("keyframe_ratio=0.1",))]
    assert run_variants(smoke_repo, variants, jobs=1, poll_s=2) == ["queue-bad"]
    err = capsys.readouterr().err
    line = next(line for line in err.splitlines() if "queue-bad" in line)
    assert "failed (rollout.batch_size=0)" in line and "failed.log" in line
    log = (smoke_repo / "reports" / "paper" / "runs" / "queue-bad" / "failed.log").read_text()
    assert "batch_size" in log
    assert (smoke_repo / "reports" / "paper" / "runs" / "queue-k9" / "eval.json").is_file()


def test_replacing_pretrained_weights_makes_the_stages_that_use_them_out_of_date(smoke_repo):
    """weight_deps: a weights folder named by params is a content-hashed dep of the stages that read it."""
    from transformers import ResNetConfig, ResNetModel

    params = yaml.safe_load((smoke_repo / "params.yaml").read_text())["train_gap"]["model"]
    resnet = ResNetConfig(
        num_channels=3,
        embedding_size=params["embedding_size"],
        hidden_sizes=params["hidden_sizes"],
        depths=params["depths"],
        layer_type=params["layer_type"],
    )
    folder = smoke_repo / "weights" / "resnet-toy"
    saved = {rel: (smoke_repo / rel).read_bytes() for rel in ("params.yaml", "dvc.lock")}
    try:
        ResNetModel(resnet).save_pretrained(folder)
        _run(
            ["kw", "params", "profile=smoke", "train_gap.model.weights=weights/resnet-toy", "--output", "params.yaml"],
            smoke_repo,
        )
        assert yaml.safe_load((smoke_repo / "params.yaml").read_text())["weight_deps"]["gap"] == "weights/resnet-toy"
        _run(["dvc", "commit", "--force", "train_gap"], smoke_repo)  # record the weights' hash as if trained on them
        assert "train_gap" not in json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout)
        torch.manual_seed(1)
        ResNetModel(resnet).save_pretrained(folder)  # new weights, same path
        status = json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout)
        changed = {
            stage
            for stage, entries in status.items()
            if any(isinstance(e, dict) and "weights/resnet-toy" in e.get("changed deps", {}) for e in entries)
        }
        assert changed == {"train_gap"}, status
    finally:
        shutil.rmtree(smoke_repo / "weights", ignore_errors=True)
        for rel, data in saved.items():
            (smoke_repo / rel).write_bytes(data)
    assert json.loads(_run(["dvc", "status", "--json"], smoke_repo).stdout) == {}
