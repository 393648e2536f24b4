"""Where quality is lost: the key-frame metrics compare generated key frames with the true frames at the true
key-frame indices, and the first generated frame with the conditioning frame."""

import numpy as np
import pytest

from kw.evaluation.evaluate import ROWS, keyframe_quality


def test_keyframe_quality_reads_the_true_frames_at_the_key_indices():
    truth = np.zeros((81, 16, 16, 3), np.uint8)
    truth[np.arange(81)] = np.arange(81)[:, None, None, None]  # frame f is all f
    keys = np.array([0, 10, 40, 80])
    generated = truth[keys].copy()
    perfect = keyframe_quality(generated, truth, keys)
    assert perfect == {"keyworld/keyframe_psnr": 100.0, "keyworld/keyframe_ssim": 1.0,
                       "keyworld/first_frame_psnr": 100.0}
    generated[1:] += 5  # every later key frame off by 5 grey levels: PSNR 20 log10(255 / 5) = 34.15 dB
    off = keyframe_quality(generated, truth, keys)
    assert off["keyworld/first_frame_psnr"] == 100.0
    assert off["keyworld/keyframe_psnr"] == pytest.approx((100.0 + 3 * 20 * np.log10(255 / 5)) / 4)
    shifted = keyframe_quality(truth[keys + 1], truth, keys)  # the frames one step late are not the key frames
    assert shifted["keyworld/keyframe_psnr"] < 60 and shifted["keyworld/first_frame_psnr"] == pytest.approx(
        20 * np.log10(255))


def test_the_vae_row_is_reported_between_keyworld_and_the_references():
    assert ROWS == ("keyworld", "vae", "oracle", "static")
