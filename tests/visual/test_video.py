"""Videos a browser plays: H.264 / yuv420p MP4s that decode back to what was written, and labelled panels with a
key-frame timeline."""

import numpy as np
import pytest

from kw.visual.video import LABEL_HEIGHT, TIMELINE_HEIGHT, labelled_panels, write_h264


def _probe(path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(meta["size"][1], meta["size"][0], 3) for f in reader]
    return meta, np.stack(frames)


def test_h264_mp4_decodes_to_the_frames_written(tmp_path):
    frames = np.zeros((12, 48, 64, 3), np.uint8)
    for i in range(12):  # a bright square moving right on a dark background
        frames[i, 16:32, 4 * i : 4 * i + 16] = (220, 60, 30)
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


def test_panels_carry_labels_and_each_a_timeline_of_its_own_key_frames():
    videos = [np.zeros((9, 16, 16, 3), np.uint8), np.full((9, 16, 16, 3), 255, np.uint8)]
    out = labelled_panels(videos, ["truth", "KeyWorld"], scale=2, keyframes=[[0, 4, 8], [2]])
    assert out.shape == (9, LABEL_HEIGHT + TIMELINE_HEIGHT + 32, 64, 3)
    np.testing.assert_array_equal(out[:, -32:, :32], 0)  # the panels, enlarged, under their timelines
    np.testing.assert_array_equal(out[:, -32:, 32:], 255)
    assert (out[0, :LABEL_HEIGHT] < 128).any()  # label text
    line = out[:, LABEL_HEIGHT : LABEL_HEIGHT + TIMELINE_HEIGHT]
    red = (line[0, -2, :, 0] > 150) & (line[0, -2, :, 1] < 100)  # lower half: key-frame ticks
    assert list(np.flatnonzero(red)) == [1, 2, 15, 16, 28, 29, 32 + 8, 32 + 9]  # 0, 4, 8 of 0..8; then 2
    for panel in (slice(0, 32), slice(32, 64)):  # each panel's cursor moves along under it
        cursor = [int(np.flatnonzero(line[i, 1, panel].max(axis=1) < 50)[0]) for i in range(9)]
        assert cursor == sorted(cursor) and cursor[0] <= 2 and cursor[-1] >= 27, cursor
    bare = labelled_panels(videos, ["truth", "KeyWorld"], scale=2, keyframes=[None, [2]])
    tick_row = bare[0, LABEL_HEIGHT + TIMELINE_HEIGHT - 2]
    assert not ((tick_row[:32, 0] > 150) & (tick_row[:32, 1] < 100)).any()  # no ticks over the first
    narrow = labelled_panels(videos, ["a long label for a narrow panel", ""], scale=1)
    assert (narrow[0, :LABEL_HEIGHT, :16] < 128).any() and not (narrow[0, :LABEL_HEIGHT, 17:] < 128).any()  # fits
    with pytest.raises(ValueError):
        labelled_panels(videos, ["one label"])
    with pytest.raises(ValueError, match="key-frame lists"):
        labelled_panels(videos, ["a", "b"], keyframes=[[0]])


def test_gif_loops_at_the_frame_rate_and_keeps_the_pictures(tmp_path):
    from PIL import Image

    from kw.visual.video import write_gif

    frames = np.zeros((10, 24, 32, 3), np.uint8)
    for i in range(10):
        frames[i, 4:12, 3 * i : 3 * i + 8] = (220, 60, 30)
    write_gif(tmp_path / "t.gif", frames, fps=16)
    with Image.open(tmp_path / "t.gif") as gif:
        # GIF delays are in centiseconds
        assert gif.n_frames == 10 and gif.info["loop"] == 0 and gif.info["duration"] == 60
        decoded = []
        for i in range(gif.n_frames):
            gif.seek(i)
            decoded.append(np.asarray(gif.convert("RGB")))
    assert np.abs(np.stack(decoded).astype(int) - frames).mean() < 3
    with pytest.raises(ValueError, match="uint8"):
        write_gif(tmp_path / "x.gif", frames.astype(np.float32), fps=16)
