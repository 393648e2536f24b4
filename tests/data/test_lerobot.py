"""The LeRobot reader: datasets the project writes in LeRobot's layouts (v2.1: one parquet and mp4 per episode;
v3.0: several episodes per parquet and, independently, per mp4; PNG images in the rows, AV1 or H.264 videos) prepare
to the same episodes as the LIBERO files they came from, and every malformed part is one error naming the file,
episode and key."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import marked_demo
from kw.data import procedural
from kw.data.config import DataConfig, LerobotKeys, PrepareConfig, parse_column
from kw.data.lerobot import LerobotDataset, LerobotFormatError, check_root, state_widths
from kw.data.media import decode_video_frames
from kw.data.prepare import prepare_dataset
from kw.data.prepared_split import PreparedDataset
from kw.config import ConfigError
from kw.data.config import SimulateConfig
from kw.errors import InputError
from lerobot_writer import IMAGE, write_av1, write_dataset, write_v21_images, write_v30_video

CFG = dict(frames=17, min_steps=17, height=32, width=32, train_suites=["libero_90"], eval_suites=["libero_object"])
SUITES = ("libero_90", "libero_object")


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    procedural.generate(root, SimulateConfig(backend="procedural", train_tasks=2, eval_tasks=1, demos_per_task=2,
                                             eval_demos_per_task=2, image_size=64))
    return root


@pytest.fixture(scope="module")
def libero_prepared(raw, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prepared") / "libero"
    prepare_dataset(raw, out, PrepareConfig(**CFG))
    return out


@pytest.fixture(scope="module")
def images_root(raw, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("lerobot_images")
    for suite in SUITES:
        write_v21_images(raw, suite, root / suite)
    return root


@pytest.fixture(scope="module")
def video_root(raw, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("lerobot_video")
    for suite in SUITES:
        write_v30_video(raw, suite, root / suite, episodes_per_file=2)
    return root


def _prepare_lerobot(root: Path, out: Path, keys: LerobotKeys = LerobotKeys(), **cfg):
    return prepare_dataset(root, out, PrepareConfig(**{**CFG, "flip": "none", **cfg}), "lerobot", keys)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(255 ** 2 / np.mean((a.astype(float) - b.astype(float)) ** 2)))


def _assert_same_episodes(lerobot_dir: Path, libero_dir: Path, lossless: bool) -> None:
    """Same episodes, steps, states and instructions; frames equal (lossless) or above 30 dB PSNR (lossy video)."""
    for split in ("train", "eval"):
        with PreparedDataset(lerobot_dir / f"{split}.h5") as a, PreparedDataset(libero_dir / f"{split}.h5") as b:
            assert len(a) == len(b) > 0
            assert a.state_names == ["ee_ori", "ee_pos", "gripper_states"]
            assert a.column("instruction") == b.column("instruction")
            assert a.column("suite") == b.column("suite")
            for i in range(len(a)):
                x, y = a[i], b[i]
                np.testing.assert_array_equal(x.steps, y.steps)
                assert (x.raw_steps, x.kept_steps) == (y.raw_steps, y.kept_steps)
                for name in a.state_names:  # float32 in LeRobot, float64 in LIBERO
                    np.testing.assert_allclose(x.states[name], y.states[name], rtol=1e-6, atol=1e-6)
                if lossless:
                    np.testing.assert_array_equal(x.frames, y.frames)
                else:
                    assert _psnr(x.frames, y.frames) > 30, (split, i, _psnr(x.frames, y.frames))
                assert x.source == f"{x.suite}/episode_{int(x.demo.split('_')[1]):06d}"


@pytest.mark.parametrize("version, images", [("v2.1", "png"), ("v2.1", "h264"), ("v3.0", "png"), ("v3.0", "av1")])
def test_every_layout_prepares_to_the_libero_files_episodes(version, images, raw, libero_prepared, tmp_path):
    root = tmp_path / "lerobot"
    for suite in SUITES:
        write_dataset(raw, suite, root / suite, version, images, episodes_per_file=2, episodes_per_video=3)
    ds = LerobotDataset(root / "libero_90")
    assert ds.version == version and ds.video_keys == ([] if images == "png" else [IMAGE])
    if version == "v3.0":  # 4 episodes: data files split 2 + 2, videos 3 + 1
        assert [e.data_file.name for e in ds.episodes] == ["file-000.parquet"] * 2 + ["file-001.parquet"] * 2
        if images != "png":
            assert [e.videos[IMAGE][0].name for e in ds.episodes] == ["file-000.mp4"] * 3 + ["file-001.mp4"]
            assert ds.episodes[1].videos[IMAGE][1] > 0 and ds.episodes[3].videos[IMAGE][1] == 0
    meta = _prepare_lerobot(root, tmp_path / "out")
    assert meta["counts"]["episodes_out"] == meta["counts"]["episodes_in"] == 6
    _assert_same_episodes(tmp_path / "out", libero_prepared, lossless=images == "png")


def test_video_frames_are_the_ones_at_the_requested_times(tmp_path):
    """Frame k of a video is told apart from its neighbours: each decoded frame is nearest to its own source."""
    rng = np.random.default_rng(0)
    frames = [np.full((64, 64, 3), v, np.uint8) + rng.integers(0, 8, (64, 64, 3), dtype=np.uint8)
              for v in range(0, 240, 8)]  # 30 frames, each a distinct grey level
    write_av1(frames, tmp_path / "v.mp4", 64, 64)
    wanted = np.array([0, 3, 4, 17, 29])
    error = lambda path, problem: LerobotFormatError(path, "episode_0", IMAGE, problem)  # noqa: E731
    got = decode_video_frames(tmp_path / "v.mp4", wanted / 20.0, error)
    levels = np.array([f.mean() for f in frames])
    assert [int(np.abs(levels - g.mean()).argmin()) for g in got] == wanted.tolist()
    assert decode_video_frames(tmp_path / "v.mp4", np.zeros(0), error).shape == (0, 0, 0, 3)
    with pytest.raises(LerobotFormatError, match=r"v.mp4: episode_0/observation.images.image: no frame at 2.0000 s "
                                                 r"\(the nearest frame is 0.5500 s away"):
        decode_video_frames(tmp_path / "v.mp4", np.array([1.0, 2.0]), error)
    with pytest.raises(LerobotFormatError, match=r"no frame at 0.1250 s \(the nearest frame is 0.0250 s away"):
        decode_video_frames(tmp_path / "v.mp4", np.array([0.125]), error)  # between two frames: not guessed


def test_parse_column_and_state_widths(images_root):
    """Slices of a vector feature: widths from info.json; one outside the feature or empty is an error."""
    assert parse_column("observation.state[0:3]") == ("observation.state", slice(0, 3))
    assert parse_column(" action ") == ("action", None)
    assert parse_column("observation.state[6:]") == ("observation.state", slice(6, None))
    with pytest.raises(ValueError, match="expected a column name"):
        parse_column("observation.state[0:3")
    ds = LerobotDataset(images_root / "libero_90")
    where = images_root / "libero_90" / "meta" / "info.json"
    mapping = {"ee_pos": "observation.state[0:3]", "gripper_states": "observation.state[6:]",
               "robot_states": "observation.state"}
    assert state_widths(ds.info, mapping, where) == {"ee_pos": 3, "gripper_states": 2, "robot_states": 8}
    for bad in ("observation.state[8:]", "observation.state[6:12]", "observation.state[5:3]"):
        with pytest.raises(LerobotFormatError, match=r"info.json: observation.state: data.lerobot.states.ee_pos=.*"
                                                     r"must select 1..8 of its 8 values"):
            state_widths(ds.info, {"ee_pos": bad}, where)


def test_the_mapping_is_validated_on_load():
    with pytest.raises(ConfigError, match=r"data.lerobot.states=.*unknown \['elbow'\]"):
        LerobotKeys(states={"elbow": "observation.state[0:3]"})
    with pytest.raises(ConfigError, match=r"data.lerobot.states.ee_pos='observation.state\[0:': "):
        LerobotKeys(states={"ee_pos": "observation.state[0:"})
    with pytest.raises(ConfigError, match=r"data.lerobot.cameras=.*unknown \['top'\]"):
        LerobotKeys(cameras={"top": IMAGE})
    with pytest.raises(ConfigError, match=r"data.lerobot_root='': data.source=lerobot needs the absolute path"):
        DataConfig(source="lerobot")
    with pytest.raises(ConfigError, match=r"data.lerobot_root='rel/path': data.source=lerobot needs"):
        DataConfig(source="lerobot", lerobot_root="rel/path")


def test_check_root_names_what_is_missing(images_root, tmp_path):
    check_root(images_root, {"prepare.train_suites": ["libero_90"], "prepare.eval_suites": ["libero_object"]})
    with pytest.raises(InputError, match=r"suite 'libero_10' of prepare.eval_suites has no LeRobot dataset "
                                         r"\(this root holds libero_90, libero_object\)"):
        check_root(images_root, {"prepare.eval_suites": ["libero_10"]})
    with pytest.raises(InputError, match=r"no LeRobot dataset in it"):
        check_root(tmp_path, {"prepare.train_suites": ["libero_90"]})


def _copy(root: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "root"
    shutil.copytree(root, copy)
    return copy


def test_bad_datasets_are_one_error_naming_file_episode_and_key(images_root, video_root, tmp_path):
    root = _copy(images_root, tmp_path)
    info = root / "libero_90" / "meta" / "info.json"
    meta = json.loads(info.read_text())
    info.write_text(json.dumps({**meta, "codebase_version": "v1.6"}))
    with pytest.raises(LerobotFormatError, match=r"info.json: codebase_version: 'v1.6' is not supported"):
        _prepare_lerobot(root, tmp_path / "a")
    info.write_text(json.dumps(meta))

    # a column the mapping names is absent from one episode's parquet file
    data = root / "libero_object" / "data" / "chunk-000" / "episode_000001.parquet"
    pq.write_table(pq.read_table(data).drop_columns(["action"]), data)
    with pytest.raises(LerobotFormatError, match=r"episode_000001.parquet: episode_1/action: missing column"):
        _prepare_lerobot(root, tmp_path / "b")
    # ... skipped with on_bad_episode=skip, and counted
    counts = _prepare_lerobot(root, tmp_path / "c", on_bad_episode="skip")["counts"]
    assert counts["dropped_bad_episode"] == 1 and counts["episodes_out"] == 5

    # a slice past the column's width, an image feature the dataset lacks
    with pytest.raises(LerobotFormatError, match=r"observation.state: data.lerobot.states.ee_pos='observation.state"
                                                 r"\[6:12\]': the slice must select 1..8"):
        _prepare_lerobot(images_root, tmp_path / "d", LerobotKeys(states={"ee_pos": "observation.state[6:12]"}))
    with pytest.raises(LerobotFormatError, match=r"info.json: observation.images.top: no such feature"):
        _prepare_lerobot(images_root, tmp_path / "e", LerobotKeys(cameras={"agentview_rgb": "observation.images.top"}))

    # a missing video file (v3.0)
    root = _copy(video_root, tmp_path / "v")
    (root / "libero_object" / "videos" / IMAGE / "chunk-000" / "file-000.mp4").unlink()
    with pytest.raises(LerobotFormatError, match=r"file-000.mp4: episode_0/observation.images.image: video file not "
                                                 r"found"):
        _prepare_lerobot(root, tmp_path / "f")
    assert not (tmp_path / "f").exists()  # nothing half-written

    # a null in a vector column; task strings lost (tasks.parquet written without pandas' index metadata)
    root = _copy(images_root, tmp_path / "n")
    data = root / "libero_90" / "data" / "chunk-000" / "episode_000000.parquet"
    table = pq.read_table(data)
    actions = table.column("action").to_pylist()
    actions[3] = None
    pq.write_table(table.set_column(table.schema.get_field_index("action"), "action",
                                    pa.array(actions, table.schema.field("action").type)), data)
    with pytest.raises(LerobotFormatError, match=r"episode_000000.parquet: episode_0/action: null at step 3"):
        _prepare_lerobot(root, tmp_path / "g")
    root = _copy(video_root, tmp_path / "t")
    tasks = root / "libero_90" / "meta" / "tasks.parquet"
    pq.write_table(pa.table({"task_index": pq.read_table(tasks).column("task_index")}), tasks)
    with pytest.raises(LerobotFormatError, match=r"tasks.parquet: task: no task strings"):
        _prepare_lerobot(root, tmp_path / "h")


def test_video_start_times_that_miss_the_frames_are_an_error(raw, tmp_path):
    """A recorded from_timestamp 0.6 frame periods off (frames would silently be their neighbours') fails, naming
    the video and episode."""
    root = tmp_path / "lerobot"
    for suite in SUITES:
        write_dataset(raw, suite, root / suite, "v3.0", "av1", video_offset=0.6 / 20)
    with pytest.raises(LerobotFormatError, match=r"file-000.mp4: episode_0/observation.images.image: no frame at "
                                                 r"[0-9.]+ s \(the nearest frame is 0.0200 s away; 17 of 17"):
        _prepare_lerobot(root, tmp_path / "out")


def test_missing_joint_states_are_named_when_key_frames_ask_for_them(images_root, tmp_path):
    """LeRobot's LIBERO state has no joint angles; the key-frame stage says which states the data has."""
    _prepare_lerobot(images_root, tmp_path / "out")
    with PreparedDataset(tmp_path / "out" / "train.h5") as ds:
        with pytest.raises(InputError, match=r"keyframes.state_keys \['joint_states'\] not in the prepared states"):
            ds.state_vectors(["ee_pos", "joint_states", "gripper_states"])
        assert ds.state_vectors(["ee_pos", "gripper_states"]).shape == (len(ds), 17, 5)


def test_each_prepared_video_frame_is_its_own_steps_frame(make_libero, tmp_path):
    """Frame alignment inside multi-episode AV1 videos (and a too-short episode counted, not decoded): each step's
    frame carries a block of grey level ``7 * step % 250 + 1`` (neighbouring steps 7 levels apart), and the prepared
    frames read back the steps prepare chose, for the second episode of a file as for the first."""
    def demo(steps: int) -> dict:
        d = marked_demo(steps)
        level = (7 * np.arange(steps)) % 250 + 1
        up = np.zeros((steps, 64, 64, 3), np.uint8)
        up[:, :32, :16] = level[:, None, None, None]
        d["obs/agentview_rgb"] = up[:, ::-1, ::-1].copy()
        return d

    make_libero("libero_90", "KITCHEN_SCENE1_lift_the_cube", {"demo_0": demo(120), "demo_1": demo(150),
                                                               "demo_2": demo(12)})  # too short: dropped
    make_libero("libero_object", "LIVING_ROOM_SCENE1_pick_the_cube", {"demo_0": demo(100)})
    root = tmp_path / "lerobot"
    for suite in SUITES:
        write_v30_video(tmp_path / "raw", suite, root / suite, episodes_per_file=2)
    counts = _prepare_lerobot(root, tmp_path / "out")["counts"]
    assert (counts["episodes_in"], counts["dropped_too_short"]) == (4, 1)
    with PreparedDataset(tmp_path / "out" / "train.h5") as ds:
        assert len(ds) == 2
        for i in range(2):
            ep = ds[i]
            block = ep.frames[:, 4:12, 2:6].reshape(len(ep.steps), -1).mean(axis=1)  # inside the block (32x32 frames)
            np.testing.assert_allclose(block, (7 * ep.steps) % 250 + 1, atol=2.5)
            np.testing.assert_array_equal(ep.states["ee_pos"][:, 0], ep.steps)  # states at the same steps
