"""Test helper: LIBERO-schema task files -> LeRobot datasets (v2.1 with images in parquet, v3.0 with AV1 videos),
laid out as LeRobot writes them (``lerobot.datasets.lerobot_dataset``), one dataset per suite.

What LeRobot's LIBERO conversions do, so the prepared episodes can be compared with the LIBERO path's:
images turned upright (LIBERO stores them upside down), ``observation.state`` = ee_pos (3) + ee_ori (3) +
gripper_states (2) in float32, ``action`` (7) float32, one task string per episode, every step kept.
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path
from typing import Iterable, List

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from kw.data.libero import RawEpisode, iter_suites, iter_task_episodes

IMAGE = "observation.images.image"
FPS = 20  # LIBERO's control rate


def lerobot_state(ep: RawEpisode) -> np.ndarray:
    """``(T, 8) float32``: the 8-d state of LeRobot's LIBERO conversions."""
    return np.concatenate([ep.states["ee_pos"], ep.states["ee_ori"], ep.states["gripper_states"]], 1).astype(np.float32)


def upright(frames: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(frames[:, ::-1, ::-1])


def _features(image_dtype: str, height: int, width: int) -> dict:
    image = {"dtype": image_dtype, "shape": [height, width, 3], "names": ["height", "width", "channel"]}
    if image_dtype == "video":
        image["info"] = {"video.height": height, "video.width": width, "video.codec": "av1",
                         "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": FPS,
                         "video.channels": 3, "has_audio": False}
    return {IMAGE: image,
            "observation.state": {"dtype": "float32", "shape": [8], "names": ["state"]},
            "action": {"dtype": "float32", "shape": [7], "names": ["actions"]},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None}}


def _rows(ep: RawEpisode, episode: int, start: int, task: int, images=None) -> pa.Table:
    n = ep.num_steps
    columns = {
        "observation.state": pa.array(list(lerobot_state(ep)), pa.list_(pa.float32())),
        "action": pa.array(list(ep.actions.astype(np.float32)), pa.list_(pa.float32())),
        "timestamp": pa.array([float(Fraction(i, FPS)) for i in range(n)], pa.float32()),
        "frame_index": pa.array(range(n), pa.int64()),
        "episode_index": pa.array([episode] * n, pa.int64()),
        "index": pa.array(range(start, start + n), pa.int64()),
        "task_index": pa.array([task] * n, pa.int64()),
    }
    if images is not None:  # the HF datasets Image feature: a {bytes, path} struct of PNG bytes
        png = [cv2.imencode(".png", cv2.cvtColor(f, cv2.COLOR_RGB2BGR))[1].tobytes() for f in images]
        columns[IMAGE] = pa.array([{"bytes": b, "path": None} for b in png],
                                  pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    return pa.table(columns)


def _episodes(raw_root: Path, suite: str) -> List[RawEpisode]:
    return [ep for _, path in iter_suites(raw_root, [suite]) for ep in iter_task_episodes(path, suite)]


def write_v21_images(raw_root: Path, suite: str, out: Path) -> int:
    """One v2.1 dataset of ``suite``'s episodes, images PNG-encoded inside the parquet rows. Returns episodes."""
    episodes = _episodes(raw_root, suite)
    tasks = sorted({ep.instruction for ep in episodes})
    h, w = episodes[0].frames.shape[1:3]
    start = 0
    (out / "meta").mkdir(parents=True)
    with open(out / "meta" / "episodes.jsonl", "w") as meta:
        for i, ep in enumerate(episodes):
            path = out / "data" / f"chunk-{i // 1000:03d}" / f"episode_{i:06d}.parquet"
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(_rows(ep, i, start, tasks.index(ep.instruction), upright(ep.frames)), path)
            meta.write(json.dumps({"episode_index": i, "tasks": [ep.instruction], "length": ep.num_steps}) + "\n")
            start += ep.num_steps
    (out / "meta" / "tasks.jsonl").write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n"
                                                      for i, t in enumerate(tasks)))
    info = {"codebase_version": "v2.1", "robot_type": "panda", "total_episodes": len(episodes), "total_frames": start,
            "total_tasks": len(tasks), "total_videos": 0, "total_chunks": 1, "chunks_size": 1000, "fps": FPS,
            "splits": {"train": f"0:{len(episodes)}"},
            "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet", "video_path": None,
            "features": _features("image", h, w)}
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return len(episodes)


def write_av1(frames: Iterable[np.ndarray], path: Path, height: int, width: int) -> None:
    """Frames ``(H, W, 3) uint8`` RGB -> an AV1 (SVT-AV1) mp4 at ``FPS``, as LeRobot encodes its videos."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libsvtav1", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"crf": "20", "g": "2", "preset": "12"}
        for image in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def write_v30_video(raw_root: Path, suite: str, out: Path, episodes_per_file: int = 2) -> int:
    """One v3.0 dataset: ``episodes_per_file`` episodes per data parquet and per AV1 mp4. Returns episodes."""
    episodes = _episodes(raw_root, suite)
    tasks = sorted({ep.instruction for ep in episodes})
    h, w = episodes[0].frames.shape[1:3]
    rows, start = [], 0
    for file_index in range((len(episodes) + episodes_per_file - 1) // episodes_per_file):
        chunk = list(enumerate(episodes))[file_index * episodes_per_file:(file_index + 1) * episodes_per_file]
        tables, frames, seconds = [], [], 0.0
        for i, ep in chunk:
            tables.append(_rows(ep, i, start, tasks.index(ep.instruction)))
            duration = ep.num_steps / FPS
            rows.append({"episode_index": i, "tasks": [ep.instruction], "length": ep.num_steps,
                         "data/chunk_index": 0, "data/file_index": file_index,
                         "dataset_from_index": start, "dataset_to_index": start + ep.num_steps,
                         f"videos/{IMAGE}/chunk_index": 0, f"videos/{IMAGE}/file_index": file_index,
                         f"videos/{IMAGE}/from_timestamp": seconds, f"videos/{IMAGE}/to_timestamp": seconds + duration,
                         "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
            frames.extend(upright(ep.frames))
            seconds += duration
            start += ep.num_steps
        data = out / "data" / "chunk-000" / f"file-{file_index:03d}.parquet"
        data.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(tables), data)
        write_av1(frames, out / "videos" / IMAGE / "chunk-000" / f"file-{file_index:03d}.mp4", h, w)
    (out / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    pd.DataFrame(rows).to_parquet(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    pd.DataFrame({"task_index": range(len(tasks))}, index=pd.Index(tasks, name="task")).to_parquet(
        out / "meta" / "tasks.parquet")
    info = {"codebase_version": "v3.0", "robot_type": "panda", "total_episodes": len(episodes), "total_frames": start,
            "total_tasks": len(tasks), "chunks_size": 1000, "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 500, "fps": FPS, "splits": {"train": f"0:{len(episodes)}"},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
            "features": _features("video", h, w)}
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return len(episodes)
