"""The prepared split's frame chunks: a whole episode per chunk at small sizes, one frame per chunk at the paper's
768x1360, so that a training sample reads only the frames it uses."""

import h5py
import numpy as np
import pytest

from kw.data.prepared_split import PreparedDataset, PreparedEpisode, PreparedWriter, frames_per_chunk
from kw.training.samples import EpisodeReader


@pytest.mark.parametrize(
    "size, expected",
    [((81, 64, 64), 81), ((81, 32, 32), 81), ((81, 128, 128), 21), ((81, 768, 1360), 1), ((9, 16, 16), 9)],
)
def test_frames_per_chunk(size, expected):
    assert frames_per_chunk(*size) == expected


@pytest.mark.parametrize("height, width, whole", [(16, 16, True), (384, 680, False)])
def test_frames_at_reads_the_named_frames(tmp_path, height, width, whole):
    frames = 9
    video = np.random.default_rng(0).integers(0, 255, (frames, height, width, 3), dtype=np.uint8)
    with PreparedWriter(tmp_path / "s.h5", frames, height, width, {"ee_pos": 3}, fps=16) as writer:
        writer.append(
            PreparedEpisode(
                video,
                {"ee_pos": np.zeros((frames, 3))},
                np.arange(frames),
                "x",
                "libero_10",
                "t",
                "x.hdf5",
                "demo_0",
                frames,
                frames,
            )
        )
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["frames"].chunks[1] == (frames if whole else frames_per_chunk(frames, height, width))
    with PreparedDataset(tmp_path / "s.h5") as ds:
        assert ds.whole_episode_chunks == whole
        assert np.array_equal(ds.frames_at(0, [7, 2]), video[[7, 2]])
    reader = EpisodeReader(tmp_path / "s.h5")
    assert np.array_equal(reader.frames_at(0, [0, 4, 8]), video[[0, 4, 8]])
    assert np.array_equal(reader.frames_at(0, range(1, 9, 3)), video[1:9:3])
