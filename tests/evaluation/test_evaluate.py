"""Where quality is lost: the key-frame metrics compare generated key frames with the true frames at the true
key-frame indices, and the first generated frame with the conditioning frame. The conditioning frame is never
scored in a row's PSNR / SSIM."""

import numpy as np
import pytest

import pandas as pd

from kw.evaluation.evaluate import (
    ROWS,
    claims_metrics,
    comparisons,
    keyframe_quality,
    predicted_quality,
    split_timing,
    summarise,
)


def test_keyframe_quality_reads_the_true_frames_at_the_key_indices():
    truth = np.zeros((81, 16, 16, 3), np.uint8)
    truth[np.arange(81)] = np.arange(81)[:, None, None, None]  # frame f is all f
    keys = np.array([0, 10, 40, 80])
    generated = truth[keys].copy()
    perfect = keyframe_quality(generated, truth, keys)
    assert perfect == {
        "keyworld/keyframe_psnr": 100.0,
        "keyworld/keyframe_ssim": 1.0,
        "keyworld/first_frame_psnr": 100.0,
    }
    generated[1:] += 5  # every later key frame off by 5 grey levels: PSNR 20 log10(255 / 5) = 34.15 dB
    off = keyframe_quality(generated, truth, keys)
    assert off["keyworld/first_frame_psnr"] == 100.0
    assert off["keyworld/keyframe_psnr"] == pytest.approx(20 * np.log10(255 / 5))  # key frames 1..3 only
    late = keyframe_quality(truth[np.minimum(keys + 1, 80)], truth, keys)  # one frame late: not the key frames
    one_off = 20 * np.log10(255)  # frames one grey level apart
    assert late["keyworld/keyframe_psnr"] == pytest.approx((2 * one_off + 100.0) / 3)  # the last one is frame 80
    assert late["keyworld/first_frame_psnr"] == pytest.approx(one_off)


def test_the_conditioning_frame_is_not_scored():
    truth = np.random.default_rng(0).integers(0, 256, (5, 16, 16, 3), dtype=np.uint8)
    static = np.repeat(truth[:1], 5, axis=0)
    wrong_first = truth.copy()
    wrong_first[0] = 255 - truth[0]
    assert predicted_quality(wrong_first, truth) == {"psnr": 100.0, "ssim": 1.0}  # frame 0 counts for nothing
    scored = predicted_quality(static, truth)
    expected = np.mean([10 * np.log10(255.0**2 / np.mean((truth[0].astype(float) - t) ** 2)) for t in truth[1:]])
    assert scored["psnr"] == pytest.approx(expected)  # the mean over frames 1..4, no 100 dB frame averaged in
    assert scored["psnr"] < 12


def test_the_vae_row_is_reported_between_keyworld_and_the_references():
    assert ROWS == ("keyworld", "vae", "oracle", "retrieval", "task_mean", "static")


def test_overall_means_leave_the_seen_task_suite_out():
    table = pd.DataFrame(
        {
            "episode": [0, 1, 2],
            "suite": ["libero_10", "libero_goal", "libero_90_heldin"],
            "instruction": ["a", "b", "c"],
            "keyworld/psnr": [10.0, 20.0, 40.0],
            "task_mean/psnr": [np.nan, np.nan, 30.0],
        }
    )
    metrics = summarise(table)
    assert metrics["episodes"] == 2 and metrics["keyworld/psnr"] == 15.0
    assert (metrics["libero_10/episodes"], metrics["libero_90_heldin/episodes"]) == (1, 1)
    assert metrics["keyworld/libero_90_heldin/psnr"] == 40.0 and metrics["task_mean/libero_90_heldin/psnr"] == 30.0
    assert "task_mean/psnr" not in metrics  # no held-out episode has a task mean
    claims = comparisons(table)
    assert claims[["group", "b", "difference"]].values.tolist() == [["libero_90_heldin", "task_mean", 10.0]]
    flat = claims_metrics(claims)  # one episode: the interval is the difference itself
    assert flat == {f"libero_90_heldin/keyworld-task_mean/psnr/{part}": 10.0 for part in ("difference", "low", "high")}


def test_claims_over_the_held_out_suites_have_no_suite_prefix():
    table = pd.DataFrame(
        {
            "episode": range(4),
            "suite": ["libero_10"] * 4,
            "instruction": list("abcd"),
            "keyworld/psnr": [11.0, 12.0, 13.0, 14.0],
            "static/psnr": [10.0, 10.0, 10.0, 10.0],
        }
    )
    flat = claims_metrics(comparisons(table))
    assert flat["keyworld-static/psnr/difference"] == 2.5 and flat["libero_10/keyworld-static/psnr/difference"] == 2.5
    assert 1.0 <= flat["keyworld-static/psnr/low"] < 2.5 < flat["keyworld-static/psnr/high"] <= 4.0


def test_measured_times_go_to_their_own_file():
    metrics = {
        "keyworld/psnr": 17.0,
        "time_total": 0.3,
        "libero_10/time_gap": 0.01,
        "time_share_gap_interpolate": 0.8,
        "libero_10/gap_rmse": 2.0,
        "keyframes": 17,
    }
    computed, timing = split_timing(metrics)
    assert computed == {"keyworld/psnr": 17.0, "libero_10/gap_rmse": 2.0, "keyframes": 17}
    assert timing == {"time_total": 0.3, "libero_10/time_gap": 0.01, "time_share_gap_interpolate": 0.8}
