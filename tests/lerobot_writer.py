"""Test helper: LIBERO-schema task files -> LeRobot datasets (v2.1 or v3.0; PNG images in the parquet rows, or
AV1 / H.264 videos), laid out as LeRobot writes them (``lerobot.datasets.lerobot_dataset``), one dataset per suite.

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

from kw.readers.libero import RawEpisode, iter_suites, iter_task_episodes

IMAGE = "observation.images.image"
FPS = 20  # LIBERO's control rate


def lerobot_state(ep: RawEpisode) -> np.ndarray:
    """``(T, 8) float32``: the 8-d state of LeRobot's LIBERO conversions."""
    return np.concatenate([ep.states["ee_pos"], ep.states["ee_ori"], ep.states["gripper_states"]], 1).astype(np.float32)


def upright(frames: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(frames[:, ::-1, ::-1])


def _features(image_dtype: str, height: int, width: int, codec: str = "av1") -> dict:
    image = {"dtype": image_dtype, "shape": [height, width, 3], "names": ["height", "width", "channel"]}
    if image_dtype == "video":
        image["info"] = {
            "video.height": height,
            "video.width": width,
            "video.codec": codec,
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": False,
            "video.fps": FPS,
            "video.channels": 3,
            "has_audio": False,
        }
    return {
        IMAGE: image,
        "observation.state": {"dtype": "float32", "shape": [8], "names": ["state"]},
        "action": {"dtype": "float32", "shape": [7], "names": ["actions"]},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }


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
        columns[IMAGE] = pa.array(
            [{"bytes": b, "path": None} for b in png], pa.struct([("bytes", pa.binary()), ("path", pa.string())])
        )
    return pa.table(columns)


def _episodes(raw_root: Path, suite: str) -> List[RawEpisode]:
    return [ep for _, path in iter_suites(raw_root, [suite]) for ep in iter_task_episodes(path, suite)]


def write_video(frames: Iterable[np.ndarray], path: Path, height: int, width: int, codec: str = "av1") -> None:
    """Frames ``(H, W, 3) uint8`` RGB -> an mp4 at ``FPS``: AV1 (SVT-AV1, LeRobot's default) or H.264."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libsvtav1" if codec == "av1" else "libx264", rate=FPS)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"crf": "20", "g": "2", "preset": "12"} if codec == "av1" else {"crf": "18", "g": "2"}
        for image in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def write_av1(frames: Iterable[np.ndarray], path: Path, height: int, width: int) -> None:
    write_video(frames, path, height, width, "av1")


def write_dataset(
    raw_root: Path,
    suite: str,
    out: Path,
    version: str = "v3.0",
    images: str = "av1",
    episodes_per_file: int = 2,
    episodes_per_video: int = 3,
    video_offset: float = 0.0,
) -> int:
    """One LeRobot dataset of ``suite``'s episodes. ``version`` v2.1 (one parquet and one mp4 per episode) or v3.0
    (``episodes_per_file`` episodes per data parquet and, independently, ``episodes_per_video`` per mp4, as
    LeRobot rolls its data and video files at different sizes); ``images`` png (in the rows), av1 or h264 (videos).
    ``video_offset`` (s) is added to every recorded video start time (to plant a misalignment). Returns episodes."""
    episodes = _episodes(raw_root, suite)
    tasks = sorted({ep.instruction for ep in episodes})
    h, w = episodes[0].frames.shape[1:3]
    video = images != "png"
    (out / "meta").mkdir(parents=True)
    starts = np.cumsum([0] + [ep.num_steps for ep in episodes])
    v3 = version == "v3.0"
    per_data, per_video = (episodes_per_file, episodes_per_video) if v3 else (1, 1)
    rows = []
    for i, ep in enumerate(episodes):
        data_file, video_file = i // per_data, i // per_video
        first_in_video = video_file * per_video
        seconds = float(sum(e.num_steps for e in episodes[first_in_video:i]) / FPS)
        row = {
            "episode_index": i,
            "tasks": [ep.instruction],
            "length": ep.num_steps,
            "data/chunk_index": 0,
            "data/file_index": data_file,
            "dataset_from_index": int(starts[i]),
            "dataset_to_index": int(starts[i + 1]),
            "meta/episodes/chunk_index": 0,
            "meta/episodes/file_index": 0,
            "stats/action/mean": list(ep.actions.mean(0)),
        }  # LeRobot keeps per-episode stats here too
        if video:
            row.update(
                {
                    f"videos/{IMAGE}/chunk_index": 0,
                    f"videos/{IMAGE}/file_index": video_file,
                    f"videos/{IMAGE}/from_timestamp": seconds + video_offset,
                    f"videos/{IMAGE}/to_timestamp": seconds + ep.num_steps / FPS + video_offset,
                }
            )
        rows.append(row)
    groups = [list(range(k, min(k + per_data, len(episodes)))) for k in range(0, len(episodes), per_data)]
    for number, group in enumerate(groups):
        tables = [
            _rows(
                episodes[i],
                i,
                int(starts[i]),
                tasks.index(episodes[i].instruction),
                None if video else upright(episodes[i].frames),
            )
            for i in group
        ]
        path = out / (
            "data/chunk-000/file-{:03d}.parquet".format(number)
            if v3
            else "data/chunk-000/episode_{:06d}.parquet".format(group[0])
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(tables), path)
    if video:
        for number, k in enumerate(range(0, len(episodes), per_video)):
            frames = [f for ep in episodes[k : k + per_video] for f in upright(ep.frames)]
            path = out / (
                f"videos/{IMAGE}/chunk-000/file-{number:03d}.mp4"
                if v3
                else f"videos/chunk-000/{IMAGE}/episode_{k:06d}.mp4"
            )
            write_video(frames, path, h, w, images)
    if v3:
        (out / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
        pd.DataFrame(rows).to_parquet(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
        pd.DataFrame({"task_index": range(len(tasks))}, index=pd.Index(tasks, name="task")).to_parquet(
            out / "meta" / "tasks.parquet"
        )
        paths = {
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": ("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4" if video else None),
        }
    else:
        with open(out / "meta" / "episodes.jsonl", "w") as meta:
            for row in rows:
                meta.write(json.dumps({k: row[k] for k in ("episode_index", "tasks", "length")}) + "\n")
        (out / "meta" / "tasks.jsonl").write_text(
            "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(tasks))
        )
        paths = {
            "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
            "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
            if video
            else None,
        }
    info = {
        "codebase_version": version,
        "robot_type": "panda",
        "total_episodes": len(episodes),
        "total_frames": int(starts[-1]),
        "total_tasks": len(tasks),
        "chunks_size": 1000,
        "fps": FPS,
        "splits": {"train": f"0:{len(episodes)}"},
        **paths,
        "features": _features("video" if video else "image", h, w, "h264" if images == "h264" else "av1"),
    }
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    return len(episodes)


def write_v21_images(raw_root: Path, suite: str, out: Path) -> int:
    return write_dataset(raw_root, suite, out, "v2.1", "png")


def write_v30_video(
    raw_root: Path, suite: str, out: Path, episodes_per_file: int = 2, episodes_per_video: int = 3
) -> int:
    return write_dataset(raw_root, suite, out, "v3.0", "av1", episodes_per_file, episodes_per_video)
