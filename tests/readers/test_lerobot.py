"""The LeRobot reader: datasets the project writes in LeRobot's layouts (v2.1: one parquet and mp4 per episode;
v3.0: several episodes per parquet and, independently, per mp4; PNG images in the rows, AV1 or H.264 videos) prepare
to the same episodes as the LIBERO files they came from, and every malformed part is one error naming the file,
episode and key."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from libero_writer import marked_demo
from kw.simulation import procedural
from kw.data.config import DataConfig, PrepareConfig
from kw.readers.lerobot_keys import LerobotKeys, parse_column
from kw.readers.lerobot import LerobotDataset, LerobotFormatError, check_root, state_widths
from kw.readers.media import decode_video_frames
from kw.data.prepare import prepare_dataset
from kw.data.prepared_split import PreparedDataset
from kw.config import ConfigError
from kw.simulation.config import SimulateConfig
from kw.errors import InputError
from lerobot_writer import IMAGE, write_av1, write_dataset, write_v21_images, write_v30_video

CFG = dict(frames=17, min_steps=17, height=32, width=32, train_suites=["libero_90"], eval_suites=["libero_object"])
SUITES = ("libero_90", "libero_object")


@pytest.fixture(scope="module")
def raw(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("raw")
    procedural.generate(
        root,
        SimulateConfig(
            backend="procedural", train_tasks=2, eval_tasks=1, demos_per_task=2, eval_demos_per_task=2, image_size=64
        ),
    )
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
    return float(10 * np.log10(255**2 / np.mean((a.astype(float) - b.astype(float)) ** 2)))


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
    frames = [
        np.full((64, 64, 3), v, np.uint8) + rng.integers(0, 8, (64, 64, 3), dtype=np.uint8) for v in range(0, 240, 8)
    ]  # 30 frames, each a distinct grey level
    write_av1(frames, tmp_path / "v.mp4", 64, 64)
    wanted = np.array([0, 3, 4, 17, 29])
    error = lambda path, problem: LerobotFormatError(path, "episode_0", IMAGE, problem)  # noqa: E731
    got = decode_video_frames(tmp_path / "v.mp4", wanted / 20.0, error)
    levels = np.array([f.mean() for f in frames])
    assert [int(np.abs(levels - g.mean()).argmin()) for g in got] == wanted.tolist()
    assert decode_video_frames(tmp_path / "v.mp4", np.zeros(0), error).shape == (0, 0, 0, 3)
    with pytest.raises(
        LerobotFormatError,
        match=r"v.mp4: episode_0/observation.images.image: no frame at 2.0000 s "
        r"\(the nearest frame is 0.5500 s away",
    ):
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
    mapping = {
        "ee_pos": "observation.state[0:3]",
        "gripper_states": "observation.state[6:]",
        "robot_states": "observation.state",
    }
    assert state_widths(ds.info, mapping, where) == {"ee_pos": 3, "gripper_states": 2, "robot_states": 8}
    for bad in ("observation.state[8:]", "observation.state[6:12]", "observation.state[5:3]"):
        with pytest.raises(
            LerobotFormatError,
            match=r"info.json: observation.state: data.lerobot.states.ee_pos=.*"
            r"must select 1..8 of its 8 values",
        ):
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
    with pytest.raises(
        InputError,
        match=r"suite 'libero_10' of prepare.eval_suites has no LeRobot dataset "
        r"\(this root holds libero_90, libero_object\)",
    ):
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
    with pytest.raises(
        LerobotFormatError,
        match=r"observation.state: data.lerobot.states.ee_pos='observation.state"
        r"\[6:12\]': the slice must select 1..8",
    ):
        _prepare_lerobot(images_root, tmp_path / "d", LerobotKeys(states={"ee_pos": "observation.state[6:12]"}))
    with pytest.raises(LerobotFormatError, match=r"info.json: observation.images.top: no such feature"):
        _prepare_lerobot(images_root, tmp_path / "e", LerobotKeys(cameras={"agentview_rgb": "observation.images.top"}))

    # a missing video file (v3.0)
    root = _copy(video_root, tmp_path / "v")
    (root / "libero_object" / "videos" / IMAGE / "chunk-000" / "file-000.mp4").unlink()
    with pytest.raises(
        LerobotFormatError,
        match=r"file-000.mp4: episode_0/observation.images.image: video file not "
        r"found",
    ):
        _prepare_lerobot(root, tmp_path / "f")
    assert not (tmp_path / "f").exists()  # nothing half-written

    # a null in a vector column; task strings lost (tasks.parquet written without pandas' index metadata)
    root = _copy(images_root, tmp_path / "n")
    data = root / "libero_90" / "data" / "chunk-000" / "episode_000000.parquet"
    table = pq.read_table(data)
    actions = table.column("action").to_pylist()
    actions[3] = None
    pq.write_table(
        table.set_column(
            table.schema.get_field_index("action"), "action", pa.array(actions, table.schema.field("action").type)
        ),
        data,
    )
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
    with pytest.raises(
        LerobotFormatError,
        match=r"file-000.mp4: episode_0/observation.images.image: no frame at "
        r"[0-9.]+ s \(the nearest frame is 0.0200 s away; 17 of 17",
    ):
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

    make_libero(
        "libero_90", "KITCHEN_SCENE1_lift_the_cube", {"demo_0": demo(120), "demo_1": demo(150), "demo_2": demo(12)}
    )  # too short: dropped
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


# -- malformed metadata: each mutation of a written dataset is one LerobotFormatError naming the file and key ----------

TEMPLATE_V21 = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
TEMPLATE_V30 = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_V30 = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
DROP = object()  # _info: remove the key


def _info(**changes):
    """Set (or, with DROP, remove) top-level keys of meta/info.json."""

    def edit(ds: Path) -> None:
        path = ds / "meta" / "info.json"
        info = json.loads(path.read_text())
        info.update(changes)
        path.write_text(json.dumps({k: v for k, v in info.items() if v is not DROP}))

    return edit


def _feature(name: str, value):
    def edit(ds: Path) -> None:
        path = ds / "meta" / "info.json"
        info = json.loads(path.read_text())
        info["features"][name] = value
        path.write_text(json.dumps(info))

    return edit


def _rename_feature(old: str, new: str):
    def edit(ds: Path) -> None:
        path = ds / "meta" / "info.json"
        info = json.loads(path.read_text())
        info["features"][new] = info["features"].pop(old)
        path.write_text(json.dumps(info))

    return edit


def _text(name: str, text: str | bytes):
    """Replace the file meta/<name> with ``text``."""

    def edit(ds: Path) -> None:
        path = ds / "meta" / name
        path.write_bytes(text if isinstance(text, bytes) else text.encode())

    return edit


def _jsonl_rows(name: str, change):
    """meta/<name> (JSON lines) rewritten from ``change(rows)``, rows as dicts (or other JSON values)."""

    def edit(ds: Path) -> None:
        path = ds / "meta" / name
        rows = [json.loads(line) for line in path.read_text().splitlines()]
        path.write_text("".join(json.dumps(r) + "\n" for r in change(rows)))

    return edit


def _set(row: int, **values):
    """A change of a list of rows: row ``row`` updated with ``values``."""

    def change(rows):
        rows[row] = {**rows[row], **values}
        return rows

    return change


def _episodes_v30(change, name: str = "file-000.parquet"):
    """The v3.0 episode table meta/episodes/chunk-000/file-000.parquet (a pyarrow table) rewritten from
    ``change(table)`` to ``name``."""

    def edit(ds: Path) -> None:
        folder = ds / "meta" / "episodes" / "chunk-000"
        pq.write_table(change(pq.read_table(folder / "file-000.parquet")), folder / name)

    return edit


def _column(name: str, values, type_=None):
    """A change of a table: column ``name`` replaced by ``values`` (or ``values(its values)``) of type ``type_``."""

    def change(table):
        new = values(table.column(name).to_pylist()) if callable(values) else values
        return table.set_column(table.schema.get_field_index(name), name, pa.array(new, type_))

    return change


def _tasks_v30(change):
    def edit(ds: Path) -> None:
        path = ds / "meta" / "tasks.parquet"
        change(pd.read_parquet(path)).to_parquet(path)

    return edit


V21, V30 = "v2.1 images", "v3.0 video"
MALFORMED = [  # (id, dataset, mutation of libero_90, the error's expected text naming file and key)
    # info.json: the file, its types and ranges
    ("info-not-json", V21, _text("info.json", "{fps: 20"), "libero_90/meta/info.json: unreadable JSON (Expecting"),
    ("info-not-utf8", V21, _text("info.json", b'{"fps": "\xff"}'), "meta/info.json: unreadable JSON ('utf-8' codec"),
    ("info-a-list", V21, _text("info.json", "[1, 2]"), "meta/info.json: expected a JSON object, got a list"),
    (
        "version-a-list",
        V21,
        _info(codebase_version=["v2.1"]),
        "meta/info.json: codebase_version: ['v2.1'] is not supported (expected one of v2.0, v2.1, v3.0)",
    ),
    ("fps-missing", V21, _info(fps=DROP), "meta/info.json: fps: missing"),
    (
        "fps-a-string",
        V21,
        _info(fps="20"),
        "meta/info.json: fps: '20', expected a positive number of frames per second (at most 1e+06)",
    ),
    ("fps-zero", V21, _info(fps=0), "meta/info.json: fps: 0, expected a positive number of frames per second"),
    ("fps-a-bool", V30, _info(fps=True), "meta/info.json: fps: True, expected a positive number"),
    (
        "fps-nan",
        V21,
        _info(fps=float("nan")),  # json.dumps writes NaN, as Python's json reads it
        "meta/info.json: fps: nan, expected a positive number",
    ),
    ("fps-huge", V21, _info(fps=10**400), "meta/info.json: fps: 1000000000"),
    (
        "chunks-size-zero",
        V21,
        _info(chunks_size=0),
        "meta/info.json: chunks_size: 0, expected a positive integer (episodes per chunk)",
    ),
    ("chunks-size-negative", V21, _info(chunks_size=-1000), "meta/info.json: chunks_size: -1000, expected a positive"),
    (
        "chunks-size-a-string",
        V21,
        _info(chunks_size="1000"),
        "meta/info.json: chunks_size: '1000', expected a positive",
    ),
    ("chunks-size-a-float", V30, _info(chunks_size=1000.0), "meta/info.json: chunks_size: 1000.0, expected a positive"),
    (
        "features-a-list",
        V21,
        _info(features=["action", "observation.state"]),
        "meta/info.json: features: expected a mapping of feature name -> its description, got a list",
    ),
    (
        "feature-a-list",
        V21,
        _feature("action", [7]),
        "meta/info.json: features.action: expected a mapping (dtype, shape, ...), got a list",
    ),
    (
        "feature-dtype-missing",
        V30,
        _feature("action", {"shape": [7]}),
        "meta/info.json: features.action.dtype: None, expected a string (float32, image, video, ...)",
    ),
    (
        "feature-shape-a-string",
        V21,
        _feature("observation.state", {"dtype": "float32", "shape": "8"}),
        "meta/info.json: features.observation.state.shape: '8', expected a list of non-negative integers",
    ),
    (
        "feature-shape-negative",
        V21,
        _feature("observation.state", {"dtype": "float32", "shape": [-8]}),
        "meta/info.json: features.observation.state.shape: [-8], expected a list of non-negative integers",
    ),
    # info.json: path templates (placeholders LeRobot defines, integer formats, paths inside the dataset)
    ("data-path-missing", V21, _info(data_path=DROP), "meta/info.json: data_path: missing"),
    (
        "data-path-a-number",
        V21,
        _info(data_path=5),
        "meta/info.json: data_path: 5, expected a path template "
        "(LeRobot v2.1 defines {episode_chunk}, {episode_index})",
    ),
    (
        "data-path-unknown-placeholder",
        V21,
        _info(data_path=TEMPLATE_V21.replace("episode_index", "episode_idx")),
        "meta/info.json: data_path: unknown placeholder {episode_idx} in 'data/chunk-{episode_chunk:03d}/episode_"
        "{episode_idx:06d}.parquet' (LeRobot v2.1 defines {episode_chunk}, {episode_index})",
    ),
    (
        "data-path-v2-placeholder-in-v3",
        V30,
        _info(data_path="data/episode_{episode_index:06d}.parquet"),
        "meta/info.json: data_path: unknown placeholder {episode_index} in 'data/episode_{episode_index:06d}.parquet' "
        "(LeRobot v3.0 defines {chunk_index}, {file_index})",
    ),
    (
        "data-path-positional",
        V21,
        _info(data_path="data/{}.parquet"),
        "meta/info.json: data_path: unknown placeholder {} in 'data/{}.parquet'",
    ),
    (
        "data-path-numbered",
        V21,
        _info(data_path="data/{0}.parquet"),
        "meta/info.json: data_path: unknown placeholder {0} in 'data/{0}.parquet'",
    ),
    (
        "data-path-attribute",
        V21,
        _info(data_path="data/{episode_index.real}.parquet"),
        "meta/info.json: data_path: unknown placeholder {episode_index.real}",
    ),
    (
        "data-path-item",
        V30,
        _info(data_path="data/{file_index[0]}.parquet"),
        "meta/info.json: data_path: unknown placeholder {file_index[0]}",
    ),
    (
        "data-path-video-key",
        V30,
        _info(data_path="data/{video_key}/{file_index}.parquet"),
        "meta/info.json: data_path: unknown placeholder {video_key}",
    ),
    (
        "data-path-unclosed",
        V21,
        _info(data_path="data/{episode_index.parquet"),
        "meta/info.json: data_path: malformed template 'data/{episode_index.parquet' (expected '}' before end of "
        "string)",
    ),
    (
        "data-path-stray-brace",
        V21,
        _info(data_path="data/episode}.parquet"),
        "meta/info.json: data_path: malformed template 'data/episode}.parquet' (Single '}' encountered",
    ),
    (
        "data-path-string-format",
        V21,
        _info(data_path="data/{episode_index:s}.parquet"),
        "meta/info.json: data_path: {episode_index:s} in 'data/{episode_index:s}.parquet': expected {episode_index} "
        "or {episode_index:06d} (no conversion, an integer format)",
    ),
    (
        "data-path-conversion",
        V21,
        _info(data_path="data/{episode_index!r}.parquet"),
        "meta/info.json: data_path: {episode_index!r} in 'data/{episode_index!r}.parquet': expected {episode_index}",
    ),
    (
        "data-path-huge-width",
        V21,
        _info(data_path="data/{episode_index:0999999999}.parquet"),
        "meta/info.json: data_path: {episode_index:0999999999} in ",
    ),
    (
        "data-path-nested-format",
        V21,
        _info(data_path="data/{episode_index:{episode_chunk}}.parquet"),
        "meta/info.json: data_path: {episode_index:{episode_chunk}} in ",
    ),
    (
        "data-path-precision",
        V21,
        _info(data_path="data/{episode_index:.3}.parquet"),
        "meta/info.json: data_path: {episode_index:.3} in ",
    ),
    (
        "data-path-bad-spec-combination",
        V21,
        _info(data_path="data/{episode_index:,n}.parquet"),
        "meta/info.json: data_path: 'data/{episode_index:,n}.parquet' does not format (Cannot specify ',' with 'n'.)",
    ),
    (
        "data-path-nul",
        V30,
        _info(data_path="data/\0" + TEMPLATE_V30),
        "meta/info.json: data_path: 'data/\\x00data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet' formats "
        "to 'data/\\x00data/chunk-000/file-000.parquet', a path with a NUL character",
    ),
    (
        "data-path-up-and-out",
        V21,
        _info(data_path="../../elsewhere/episode_{episode_index:06d}.parquet"),
        "meta/info.json: data_path: '../../elsewhere/episode_{episode_index:06d}.parquet' points outside the dataset "
        "folder (to '../../elsewhere/episode_000000.parquet'); expected a path relative to it, inside it",
    ),
    (
        "data-path-down-up-and-out",
        V30,
        _info(data_path="data/../../" + TEMPLATE_V30),
        "meta/info.json: data_path: 'data/../../data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet' points "
        "outside the dataset folder",
    ),
    (
        "data-path-absolute",
        V21,
        _info(data_path="/elsewhere/episode_{episode_index:06d}.parquet"),
        "meta/info.json: data_path: '/elsewhere/episode_{episode_index:06d}.parquet' points outside the dataset folder "
        "(to '/elsewhere/episode_000000.parquet')",
    ),
    (
        "data-path-absolute-by-fill",
        V21,
        _info(data_path="{episode_chunk:/>2}/x{episode_index}.parquet"),
        "meta/info.json: data_path: '{episode_chunk:/>2}/x{episode_index}.parquet' points outside the dataset folder "
        "(to '/0/x0.parquet')",
    ),
    (
        "video-path-missing",
        V30,
        _info(video_path=None),
        "meta/info.json: video_path: missing (the dataset has video features: observation.images.image)",
    ),
    (
        "video-path-unknown-placeholder",
        V30,
        _info(video_path=VIDEO_V30.replace("video_key", "camera")),
        "meta/info.json: video_path: unknown placeholder {camera} in 'videos/{camera}/chunk-{chunk_index:03d}/"
        "file-{file_index:03d}.mp4' (LeRobot v3.0 defines {chunk_index}, {file_index}, {video_key})",
    ),
    (
        "video-path-integer-video-key",
        V30,
        _info(video_path=VIDEO_V30.replace("{video_key}", "{video_key:06d}")),
        "meta/info.json: video_path: {video_key:06d} in 'videos/{video_key:06d}/chunk-{chunk_index:03d}/file-"
        "{file_index:03d}.mp4': expected {video_key} (no conversion, a string format)",
    ),
    (
        "video-path-up-and-out",
        V30,
        _info(video_path="../" + VIDEO_V30),
        "meta/info.json: video_path: '../videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4' points "
        "outside the dataset folder (to '../videos/observation.images.image/chunk-000/file-000.mp4')",
    ),
    (
        "video-key-up-and-out",
        V30,
        _rename_feature(IMAGE, "../../cam"),
        "meta/info.json: video_path: 'videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4' points "
        "outside the dataset folder (to 'videos/../../cam/chunk-000/file-000.mp4')",
    ),
    # episodes.jsonl (v2.x): indices and lengths, each episode once
    (
        "episode-index-a-string",
        V21,
        _jsonl_rows("episodes.jsonl", _set(1, episode_index="1")),
        "libero_90/meta/episodes.jsonl: line 2: episode_index '1', expected a non-negative integer",
    ),
    (
        "episode-index-a-float",
        V21,
        _jsonl_rows("episodes.jsonl", _set(1, episode_index=1.5)),
        "meta/episodes.jsonl: line 2: episode_index 1.5, expected a non-negative integer",
    ),
    (
        "episode-index-negative",
        V21,
        _jsonl_rows("episodes.jsonl", _set(0, episode_index=-1)),
        "meta/episodes.jsonl: line 1: episode_index -1, expected a non-negative integer",
    ),
    (
        "episode-index-a-bool",
        V21,
        _jsonl_rows("episodes.jsonl", _set(0, episode_index=True)),
        "meta/episodes.jsonl: line 1: episode_index True, expected a non-negative integer",
    ),
    (
        "episode-length-null",
        V21,
        _jsonl_rows("episodes.jsonl", _set(2, length=None)),
        "meta/episodes.jsonl: line 3: length null, expected a non-negative integer",
    ),
    (
        "episode-twice",
        V21,
        _jsonl_rows("episodes.jsonl", lambda rows: rows + [rows[1]]),
        "meta/episodes.jsonl: line 5: episode 1 is listed twice (also line 2): it would be prepared twice",
    ),
    (
        "episode-row-a-list",
        V21,
        _jsonl_rows("episodes.jsonl", lambda rows: [[0, 1]] + rows),
        "meta/episodes.jsonl: line 1: expected a JSON object, got [0, 1]",
    ),
    (
        "episode-tasks-null",
        V21,
        _jsonl_rows("episodes.jsonl", _set(0, tasks=[None])),
        "meta/episodes.jsonl: line 1: tasks [None], expected a list of task strings",
    ),
    (
        "episodes-not-utf8",
        V21,
        _text("episodes.jsonl", b'{"episode_index": "\xff"}\n'),
        "meta/episodes.jsonl: unreadable ('utf-8' codec can't decode byte 0xff",
    ),
    # tasks.jsonl (v2.x): each index once, each task a string
    (
        "task-null",
        V21,
        _jsonl_rows("tasks.jsonl", _set(0, task=None)),
        "libero_90/meta/tasks.jsonl: line 1: task null (task_index 0), expected the task's instruction (a non-empty "
        "string)",
    ),
    (
        "task-empty",
        V21,
        _jsonl_rows("tasks.jsonl", _set(1, task=" ")),
        "meta/tasks.jsonl: line 2: task ' ' (task_index 1), expected the task's instruction",
    ),
    (
        "task-a-number",
        V21,
        _jsonl_rows("tasks.jsonl", _set(0, task=7)),
        "meta/tasks.jsonl: line 1: task 7 (task_index 0), expected the task's instruction",
    ),
    (
        "task-index-a-string",
        V21,
        _jsonl_rows("tasks.jsonl", _set(0, task_index="0")),
        "meta/tasks.jsonl: line 1: task_index '0', expected a non-negative integer",
    ),
    (
        "task-index-twice",
        V21,
        _jsonl_rows("tasks.jsonl", _set(1, task_index=0)),
        "meta/tasks.jsonl: line 2: task_index 0 is listed twice (also line 1)",
    ),
    # the v3.0 episode table: integer columns, no nulls, each episode once
    (
        "v3-episode-index-a-float",
        V30,
        _episodes_v30(_column("episode_index", [0, 1.5, 2, 3])),
        "meta/episodes/chunk-000/file-000.parquet: episode_index: type double, expected integers",
    ),
    (
        "v3-episode-index-a-string",
        V30,
        _episodes_v30(_column("episode_index", ["0", "1", "2", "3"], pa.string())),
        "meta/episodes/chunk-000/file-000.parquet: episode_index: type string, expected integers",
    ),
    (
        "v3-episode-index-null",
        V30,
        _episodes_v30(_column("episode_index", [0, None, 2, 3], pa.int64())),
        "meta/episodes/chunk-000/file-000.parquet: episode_index: row 1: null, expected a non-negative integer",
    ),
    (
        "v3-episode-index-negative",
        V30,
        _episodes_v30(_column("episode_index", [0, 1, -2, 3])),
        "meta/episodes/chunk-000/file-000.parquet: episode_index: row 2: -2, expected a non-negative integer",
    ),
    (
        "v3-episode-index-past-int64",
        V30,
        _episodes_v30(_column("episode_index", [0, 1, 2, 2**63], pa.uint64())),
        "meta/episodes/chunk-000/file-000.parquet: episode_index: row 3: 9223372036854775808, expected a non-negative "
        "integer",
    ),
    (
        "v3-data-file-negative",
        V30,
        _episodes_v30(_column("data/file_index", [0, 0, -1, 1])),
        "meta/episodes/chunk-000/file-000.parquet: data/file_index: row 2: -1, expected a non-negative integer",
    ),
    (
        "v3-from-timestamp-nan",
        V30,
        _episodes_v30(_column(f"videos/{IMAGE}/from_timestamp", [0.0, float("nan"), 0, 0])),
        f"meta/episodes/chunk-000/file-000.parquet: videos/{IMAGE}/from_timestamp: row 1: nan, expected a "
        "non-negative number",
    ),
    (
        "v3-from-timestamp-a-string",
        V30,
        _episodes_v30(_column(f"videos/{IMAGE}/from_timestamp", ["0"] * 4, pa.string())),
        f"meta/episodes/chunk-000/file-000.parquet: videos/{IMAGE}/from_timestamp: type string, expected numbers",
    ),
    (
        "v3-rows-backwards",
        V30,
        _episodes_v30(
            lambda t: _column("dataset_to_index", lambda v: [v[0], 10, *v[2:]])(
                _column("dataset_from_index", lambda v: [v[0], 50, *v[2:]])(t)
            )
        ),
        "meta/episodes/chunk-000/file-000.parquet: dataset_to_index: row 1: 10 < dataset_from_index 50",
    ),
    (
        "v3-episode-twice",
        V30,
        _episodes_v30(lambda t: pa.concat_tables([t, t.slice(1, 1)])),
        "meta/episodes/chunk-000/file-000.parquet: episode_index: row 4: episode 1 is listed twice (also "
        "meta/episodes/chunk-000/file-000.parquet row 1): it would be prepared twice",
    ),
    (
        "v3-episode-twice-across-files",
        V30,
        _episodes_v30(lambda t: t.slice(0, 1), name="file-001.parquet"),
        "meta/episodes/chunk-000/file-001.parquet: episode_index: row 0: episode 0 is listed twice (also "
        "meta/episodes/chunk-000/file-000.parquet row 0): it would be prepared twice",
    ),
    # the v3.0 tasks table
    (
        "v3-task-null",
        V30,
        _tasks_v30(lambda f: f.set_axis(pd.Index([None, *f.index[1:]], name="task"))),
        "libero_90/meta/tasks.parquet: row 0: task null (task_index 0), expected the task's instruction (a non-empty "
        "string)",
    ),
    (
        "v3-task-index-twice",
        V30,
        _tasks_v30(lambda f: f.assign(task_index=[0] * len(f))),
        "meta/tasks.parquet: row 1: task_index 0 is listed twice (also row 0)",
    ),
    (
        "v3-task-index-null",
        V30,
        _tasks_v30(lambda f: f.assign(task_index=pd.array([None] + [1] * (len(f) - 1), "Int64"))),
        "meta/tasks.parquet: row 0: task_index null, expected a non-negative integer",
    ),
    (
        "v3-task-index-a-float",
        V30,
        _tasks_v30(lambda f: f.assign(task_index=[0.5] + [1.0] * (len(f) - 1))),
        "meta/tasks.parquet: task_index: type float64, expected integers",
    ),
]


@pytest.mark.parametrize("name, dataset, mutate, expected", MALFORMED, ids=[case[0] for case in MALFORMED])
def test_malformed_metadata_is_one_error_naming_file_and_key(
    name, dataset, mutate, expected, images_root, video_root, tmp_path
):
    """Each mutation of libero_90's metadata fails prepare (and the reader) with one line naming the file and key,
    before any episode is read: never a TypeError, KeyError, ZeroDivisionError ..., a duplicate or a "None" task."""
    root = _copy(images_root if dataset == V21 else video_root, tmp_path)
    mutate(root / "libero_90")
    with pytest.raises(LerobotFormatError) as reader:
        LerobotDataset(root / "libero_90")
    with pytest.raises(LerobotFormatError) as prepared:
        _prepare_lerobot(root, tmp_path / "out")
    for err in (reader.value, prepared.value):
        message = str(err)
        assert expected in message and "\n" not in message, message
        assert message.startswith(str(root / "libero_90" / "meta")), message
    assert not (tmp_path / "out").exists()
    assert str(reader.value) == str(prepared.value)


def test_the_unmutated_datasets_read(images_root, video_root):
    """The mutations' base datasets pass every check (so each case above fails by its own mutation only)."""
    for root, keys in ((images_root, []), (video_root, [IMAGE])):
        ds = LerobotDataset(root / "libero_90")
        assert [e.index for e in ds.episodes] == [0, 1, 2, 3] and ds.video_keys == keys
        assert sorted(ds.tasks) == [0, 1] and all(isinstance(t, str) and t for t in ds.tasks.values())


ODD_VALUES = [
    None,
    True,
    0,
    -1,
    2,
    1.5,
    float("nan"),
    float("inf"),
    10**30,
    "",
    "x",
    "{",
    "}",
    "{}",
    "{0}",
    "..",
    "/abs",
    [],
    [1],
    ["a"],
    {},
    {"a": 1},
    {"dtype": "video"},
]
TEMPLATE_PIECES = [
    "{",
    "}",
    "{}",
    "{0}",
    ":",
    "!r",
    "!s",
    "[0]",
    ".real",
    "..",
    "/",
    "\\",
    "\0",
    "%",
    ":>9",
    ":/^5",
    ":s",
    ":c",
    ":,",
    ":.2",
    "{episode_index}",
    "{chunk_index}",
    "{video_key}",
    "{episode_idx}",
]


@pytest.mark.parametrize("dataset", [V21, V30])
def test_any_value_in_the_metadata_reads_or_is_one_error(dataset, images_root, video_root, tmp_path):
    """Every odd JSON value at every info.json key (and feature entry), at each episodes.jsonl / tasks.jsonl field,
    and 300 seeded random edits of the path templates: the reader either opens the dataset or raises one
    LerobotFormatError line, never another exception."""
    ds = _copy(images_root if dataset == V21 else video_root, tmp_path) / "libero_90"
    meta = ds / "meta"
    originals = {p: p.read_bytes() for p in meta.glob("*.json*")}
    info = json.loads(originals[meta / "info.json"])
    rng = np.random.default_rng(29)

    def variants():
        for key in [*info, "chunks_size", "video_path"]:
            for value in ODD_VALUES:
                yield "info.json", {**info, key: value}
        for name in ("action", "observation.state", IMAGE):
            for part in ("dtype", "shape"):
                for value in ODD_VALUES:
                    yield (
                        "info.json",
                        {**info, "features": {**info["features"], name: {**info["features"][name], part: value}}},
                    )
        for _ in range(300):
            key = "data_path" if rng.random() < 0.6 or not info.get("video_path") else "video_path"
            text = info[key]
            for _ in range(rng.integers(1, 4)):
                at = int(rng.integers(0, len(text) + 1))
                text = text[:at] + str(rng.choice(TEMPLATE_PIECES)) + text[at + int(rng.integers(0, 3)) :]
            yield "info.json", {**info, key: text}
        if dataset == V21:
            for name, fields in (
                ("episodes.jsonl", ("episode_index", "length", "tasks")),
                ("tasks.jsonl", ("task_index", "task")),
            ):
                rows = [json.loads(line) for line in originals[meta / name].decode().splitlines()]
                for field in fields:
                    for value in ODD_VALUES:
                        yield name, [{**rows[0], field: value}, *rows[1:]]

    outcomes = {"read": 0, "error": 0}
    for name, content in variants():
        for path, data in originals.items():
            path.write_bytes(data)
        text = json.dumps(content) if name == "info.json" else "".join(json.dumps(r) + "\n" for r in content)
        (meta / name).write_text(text)
        try:
            LerobotDataset(ds)
            outcomes["read"] += 1
        except LerobotFormatError as err:
            assert "\n" not in str(err) and str(err).startswith(str(meta)), (name, content, str(err))
            outcomes["error"] += 1
    assert outcomes["read"] > 0 and outcomes["error"] > 300, outcomes
