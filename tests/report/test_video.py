"""Videos a browser plays: H.264 / yuv420p MP4s that decode back to what was written, and labelled panels with a
key-frame timeline."""

import numpy as np
import pytest

from kw.report.video import LABEL_HEIGHT, TIMELINE_HEIGHT, labelled_panels, write_h264


def _probe(path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in reader]
    return meta, np.stack(frames)


def test_h264_mp4_decodes_to_the_frames_written(tmp_path):
    frames = np.zeros((12, 48, 64, 3), np.uint8)
    for i in range(12):  # a bright square moving right on a dark background
        frames[i, 16:32, 4 * i:4 * i + 16] = (220, 60, 30)
    write_h264(tmp_path / "v.mp4", frames, fps=16)
    meta, decoded = _probe(tmp_path / "v.mp4")
    assert meta["codec"] == "h264" and "yuv420p" in meta["pix_fmt"] and meta["fps"] == 16
    assert decoded.shape == frames.shape
    assert np.abs(decoded.astype(int) - frames).mean() < 4  # lossy, but the same pictures
    assert not list(tmp_path.glob("*.tmp-*"))  # written under a temporary name and renamed


def test_odd_sizes_are_padded_to_even_for_yuv420p(tmp_path):
    write_h264(tmp_path / "odd.mp4", np.full((3, 33, 45, 3), 128, np.uint8), fps=10)
    meta, decoded = _probe(tmp_path / "odd.mp4")
    assert meta["size"] == (46, 34) and decoded.shape == (3, 34, 46, 3)


def test_bad_frames_are_refused(tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        write_h264(tmp_path / "x.mp4", np.zeros((3, 8, 8, 3), np.float32), fps=10)


def test_panels_carry_labels_and_a_timeline_of_the_key_frames():
    videos = [np.zeros((9, 16, 16, 3), np.uint8), np.full((9, 16, 16, 3), 255, np.uint8)]
    out = labelled_panels(videos, ["truth", "KeyWorld"], scale=2, keyframes=[0, 4, 8])
    assert out.shape == (9, LABEL_HEIGHT + 32 + TIMELINE_HEIGHT, 64, 3)
    np.testing.assert_array_equal(out[:, LABEL_HEIGHT:LABEL_HEIGHT + 32, :32], 0)  # the panels, enlarged
    np.testing.assert_array_equal(out[:, LABEL_HEIGHT:LABEL_HEIGHT + 32, 32:], 255)
    assert (out[0, :LABEL_HEIGHT] < 128).any()  # label text
    timeline = out[:, -TIMELINE_HEIGHT:]
    red = (timeline[0, -2, :, 0] > 150) & (timeline[0, -2, :, 1] < 100)  # lower half: key-frame ticks
    assert red[[0, 31, 63]].all() and not red[15]  # at frames 0, 4, 8 of 0..8
    cursor = [int(np.flatnonzero(timeline[i, 1].max(axis=1) < 50)[0]) for i in range(9)]
    assert cursor == sorted(cursor) and cursor[0] == 0 and cursor[-1] >= 60  # the current frame moves along
    narrow = labelled_panels(videos, ["a long label for a narrow panel", ""], scale=1)
    assert (narrow[0, :LABEL_HEIGHT, :16] < 128).any() and not (narrow[0, :LABEL_HEIGHT, 17:] < 128).any()  # fits
    with pytest.raises(ValueError):
        labelled_panels(videos, ["one label"])
