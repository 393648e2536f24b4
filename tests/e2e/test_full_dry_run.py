"""The full profile's code path end to end at toy widths (`make full-dry-run`): CogVideoX1.5's layout from a
checkpoint folder (patch_size_t 2, ofs, T5), a bottleneck ResNet at 224 pixels, FILM at the full pyramid depth on
144x256 frames (not a multiple of 64), disk latents, weights as DVC deps. (LoRA's save/load/resume is
tests/generator/test_lora.py's: the DAG adds nothing to it but a minute.)"""

import json
from pathlib import Path

import h5py
import pytest
import yaml

from conftest import ALL_STAGES, REPO, ran
from kw.tools.smoke_copy import make_smoke_copy, run

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def dry_repo(tmp_path_factory) -> Path:
    repo = make_smoke_copy(REPO, tmp_path_factory.mktemp("full-dry"), profile="full_dry")
    run(["kw", "dry-weights"], repo)
    return repo


def test_every_stage_of_the_full_path_runs(dry_repo):
    proc = run(["dvc", "repro"], dry_repo)
    assert ran(proc) == ALL_STAGES, proc.stdout
    params = yaml.safe_load((dry_repo / "params.yaml").read_text())
    assert params["train_interp"]["model"]["pyramid_levels"] == 7 and params["prepare"]["height"] % 64 != 0
    assert (
        params["train_generator"]["model"]["patch_size_t"] == 2 and params["train_generator"]["latent_cache"] == "disk"
    )
    with h5py.File(dry_repo / "data" / "rollout" / "rollout.h5", "r") as f:
        assert f["keyworld"].shape == (2, 81, 144, 256, 3) and f["raw_keyframes"].shape[1] == 17
    transformer = json.loads((dry_repo / "weights/dry/CogVideoX1.5-5B-I2V/transformer/config.json").read_text())
    assert transformer["patch_size_t"] == 2 and transformer["ofs_embed_dim"]
    lock = yaml.safe_load((dry_repo / "dvc.lock").read_text())["stages"]
    deps = {stage: {d["path"] for d in lock[stage]["deps"]} for stage in ("train_gap", "train_interp", "rollout")}
    assert "weights/dry/resnet-50" in deps["train_gap"]
    assert "weights/dry/film/film_net_style.safetensors" in deps["train_interp"]
    assert "weights/dry/CogVideoX1.5-5B-I2V" in deps["rollout"]
    metrics = json.loads((dry_repo / "metrics" / "eval.json").read_text())
    assert metrics["keyframes"] == 17 and metrics["episodes"] == 2
    assert run(["dvc", "status"], dry_repo).stdout.strip().endswith("up to date.")
