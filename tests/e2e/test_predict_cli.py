"""`kw predict` on the smoke run's trained models: an H.264 video of F frames, the key frames with their numbers,
and a JSON record of gaps and times."""

import json
import subprocess

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.e2e


def test_predict_writes_video_keyframes_and_record(smoke_repo, tmp_path):
    import imageio_ffmpeg

    image = np.zeros((90, 120, 3), np.uint8)  # not the model's size or aspect
    image[30:60, 40:80] = (30, 160, 220)
    cv2.imwrite(str(tmp_path / "first.png"), image)
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            "kw",
            "predict",
            "--image",
            str(tmp_path / "first.png"),
            "--instruction",
            "pick up the red cube and place it on the pink plate",
            "--models",
            str(smoke_repo / "models"),
            "--out",
            str(out),
            "--params",
            str(smoke_repo / "params.yaml"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    record = json.loads((out / "prediction.json").read_text())
    k = json.loads((smoke_repo / "models" / "generator" / "meta.json").read_text())["keyframes"]
    positions = record["keyframe_positions"]
    assert record["keyframes"] == len(positions) == k and positions[0] == 0 and positions[-1] == 80
    assert sum(record["gaps"]) == 80 and record["image_size"] == [90, 120]
    assert set(record["seconds"]) == {"generate", "gap", "interpolate", "total"}
    reader = imageio_ffmpeg.read_frames(str(out / "video.mp4"))
    meta = next(reader)
    assert meta["codec"] == "h264" and sum(1 for _ in reader) == 81
    sheet = cv2.imread(str(out / "keyframes.png"))
    assert sheet is not None and sheet.shape[1] >= k * 32
    bad = subprocess.run(
        [
            "kw",
            "predict",
            "--image",
            str(tmp_path / "first.png"),
            "--instruction",
            " ",
            "--models",
            str(smoke_repo / "models"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert (
        bad.returncode == 2
        and bad.stderr.strip() == "kw predict: error: --instruction is empty: say what the robot should do"
    )


def test_predict_runs_a_named_experiments_models_without_touching_the_workspace(smoke_repo, tmp_path):
    import sys
    from pathlib import Path

    from kw.report.paper_runs import Variant, run_variants

    run_variants(
        smoke_repo, [Variant("predict-k9", ("keyframe_ratio=0.1",))], dvc=str(Path(sys.executable).parent / "dvc")
    )  # an experiment; the workspace is put back
    workspace_k = json.loads((smoke_repo / "models" / "generator" / "meta.json").read_text())["keyframes"]
    cv2.imwrite(str(tmp_path / "first.png"), np.full((32, 32, 3), 128, np.uint8))
    proc = subprocess.run(
        [
            "kw",
            "predict",
            "--image",
            str(tmp_path / "first.png"),
            "--instruction",
            "stack the red cube on the blue cube",
            "--exp",
            "predict-k9",
            "--out",
            str(tmp_path / "o"),
        ],
        cwd=smoke_repo,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    record = json.loads((tmp_path / "o" / "prediction.json").read_text())
    assert record["experiment"] == "predict-k9" and len(record["experiment_commit"]) == 40
    assert record["keyframes"] == 9 != workspace_k == 17  # the experiment's generator (10%), not the workspace's
    assert json.loads((smoke_repo / "models" / "generator" / "meta.json").read_text())["keyframes"] == workspace_k


def test_a_failed_predict_leaves_the_previous_outputs_byte_identical(smoke_repo, tmp_path):
    """A disk that fills while the video is written (here a file-size limit, `ulimit -f`, which gives the same
    failed write without a small file system) ends in one line; the previous call's three files are untouched."""
    import resource

    from kw.rollout.predict import OUTPUTS

    cv2.imwrite(str(tmp_path / "first.png"), np.full((32, 32, 3), 90, np.uint8))
    out = tmp_path / "out"
    argv = [
        "kw",
        "predict",
        "--image",
        str(tmp_path / "first.png"),
        "--models",
        str(smoke_repo / "models"),
        "--out",
        str(out),
        "--params",
        str(smoke_repo / "params.yaml"),
        "--instruction",
    ]
    first = subprocess.run(argv + ["stack the red cube on the blue cube"], capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    before = {name: (out / name).read_bytes() for name in OUTPUTS}

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))  # under the video's size, over the record's

    second = subprocess.run(
        argv + ["pick up the blue cube and place it on the pink plate", "--seed", "3"],
        capture_output=True,
        text=True,
        preexec_fn=small_files,
    )
    assert second.returncode == 2, second.stderr
    assert "Traceback" not in second.stderr  # diffusers' loading notices come before the one error line
    assert second.stderr.strip().splitlines()[-1] == (
        f"kw predict: error: {out / 'video.mp4'}: not written, the "
        "file-size limit is reached (ulimit -f) (File too large); "
        "nothing half-written was kept: free space and rerun"
    )
    assert {name: (out / name).read_bytes() for name in OUTPUTS} == before
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)  # no staging folder left behind


def _nan_in(rel):
    def damage(models):
        from safetensors.numpy import load_file, save_file

        path = models / rel
        tensors = load_file(str(path))
        name = sorted(k for k, v in tensors.items() if v.dtype.kind == "f")[0]
        tensors[name] = tensors[name].copy()
        tensors[name].flat[0] = np.nan
        save_file(tensors, str(path))

    return damage


def _truncate(rel):
    def damage(models):
        path = models / rel
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])

    return damage


def _write(rel, text):
    def damage(models):
        (models / rel).write_text(text)

    return damage


def _drop_key(rel, key):
    def damage(models):
        record = json.loads((models / rel).read_text())
        record.pop(key)
        (models / rel).write_text(json.dumps(record))

    return damage


def _set_key(rel, key, value):
    def damage(models):
        record = json.loads((models / rel).read_text())
        record[key] = value
        (models / rel).write_text(json.dumps(record))

    return damage


@pytest.mark.parametrize(
    "damage, expected",
    [
        (_nan_in("gap/model.safetensors"), "gap: tensor "),
        (_nan_in("vae/vae/diffusion_pytorch_model.safetensors"), "vae: tensor "),
        (_truncate("generator/transformer/diffusion_pytorch_model.safetensors"), "generator: the model does not load"),
        (_write("interp/model.safetensors", ""), "interp: the model does not load"),
        (_write("interp/config.json", "{not json"), "interp"),
        (_drop_key("generator/meta.json", "height"), "generator/meta.json: no usable 'height'"),
        (_set_key("generator/meta.json", "keyframes", 0), "generator/meta.json: keyframes=0"),
    ],
    ids=[
        "nan gap",
        "nan vae",
        "truncated generator",
        "empty film",
        "garbage config",
        "meta without height",
        "meta with 0 key frames",
    ],
)
def test_a_damaged_model_folder_is_refused_in_one_line(smoke_repo, tmp_path, damage, expected):
    import shutil

    models = tmp_path / "models"
    shutil.copytree(smoke_repo / "models", models)
    damage(models)
    cv2.imwrite(str(tmp_path / "first.png"), np.full((32, 32, 3), 90, np.uint8))
    proc = subprocess.run(
        [
            "kw",
            "predict",
            "--image",
            str(tmp_path / "first.png"),
            "--instruction",
            "stack the red cube on the blue cube",
            "--models",
            str(models),
            "--out",
            str(tmp_path / "out"),
            "--params",
            str(smoke_repo / "params.yaml"),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("kw predict: error: ") and expected in last, last
    assert not (tmp_path / "out").exists()
