"""reports/index.html: its tables from the flat metrics, the episodes it shows, and the page in a real browser."""

from __future__ import annotations

import json

import cv2
import h5py
import numpy as np
import pandas as pd
import pytest

from conftest import ARTIFACTS, open_in_chromium
from kw.data.prepared_split import PreparedEpisode, PreparedWriter
from kw.evaluation.evaluate import ROWS
from kw.keyframes.selection import Selection, write_selection
from kw.report.conclusion import Finding
from kw.report.run_summary import ALL, quality_table, suites, timing_table
from kw.report.site import Clip, episodes_per_suite, figure_caption, render, smoothed, write_index

METRICS = {
    "keyframes": 3,
    "episodes": 4,
    "keyworld/psnr": 16.5,
    "keyworld/ssim": 0.7,
    "static/psnr": 15.0,
    "static/ssim": 0.75,
    "keyworld/libero_10/psnr": 16.0,
    "keyworld/libero_goal/psnr": 17.0,
    "static/libero_10/psnr": 14.0,
    "time_generate": 0.1,
    "time_gap": 0.05,
    "time_interpolate": 0.15,
    "time_total": 0.3,
    "libero_10/time_total": 0.25,
    "libero_goal/time_total": 0.35,
}
CLAIMS = {
    "keyworld-static/psnr/difference": 1.5,
    "keyworld-static/psnr/low": 1.0,
    "keyworld-static/psnr/high": 2.0,
    "keyworld-static/ssim/difference": -0.01,
    "keyworld-static/ssim/low": -0.03,
    "keyworld-static/ssim/high": 0.01,
}


def test_tables_read_the_flat_metrics():
    assert suites(METRICS) == ["libero_10", "libero_goal"]
    quality = quality_table(METRICS)
    assert quality.loc[(ALL, "keyworld"), "psnr"] == 16.5
    assert quality.loc[("libero_10", "static"), "psnr"] == 14.0
    assert np.isnan(quality.loc[("libero_goal", "static"), "psnr"])  # not in the metrics: shown as n/a
    assert list(quality.index.get_level_values(0))[: len(ROWS)] == [ALL] * len(ROWS)
    timing = timing_table(METRICS)
    assert timing.loc[ALL, "gap + interpolation share"] == pytest.approx(0.2 / 0.3)
    assert timing.loc["libero_goal", "total (s)"] == 0.35


def test_the_seen_task_suite_comes_after_the_held_out_ones():
    assert suites(
        {"keyworld/libero_90_heldin/psnr": 1, "keyworld/libero_goal/psnr": 2, "keyworld/libero_10/psnr": 3}
    ) == ["libero_10", "libero_goal", "libero_90_heldin"]


def test_episodes_per_suite_takes_the_first_of_each_in_order():
    assert episodes_per_suite(["b", "a", "b", "a", "b"], 2) == {"a": [1, 3], "b": [0, 2]}
    assert episodes_per_suite(["a", "b"], 0) == {"a": [], "b": []}


def test_render_escapes_what_it_shows():
    page = render(
        "t <1>",
        "stamp & co",
        [Finding("verdict <b>", "of 3 & 4")],
        None,
        [Clip("site/a.mp4", "s", 3, "put <the> cube", 1.5)],
        None,
        None,
        [("h", pd.DataFrame({"x": [1.0]}))],
        ["keyframes/f.png"],
    )
    assert "t &lt;1&gt;" in page and "stamp &amp; co" in page and "put &lt;the&gt; cube" in page
    assert "<li><strong>verdict &lt;b&gt;</strong> of 3 &amp; 4</li>" in page
    assert '<video src="site/a.mp4#t=1.50"' in page and '<img class="figure" src="keyframes/f.png"' in page
    assert page.index("verdict") < page.index("<video") < page.index("<details>")  # what to look at comes first


def test_figures_are_captioned_by_what_they_show():
    assert figure_caption("eval_2_frames") == (
        "The key frames of evaluation episode 2: RDP's on the first row, "
        "Uniform's on the second (frame numbers printed)."
    )
    assert figure_caption("train_0_trajectory").startswith("The normalised robot state of training episode 0")
    assert figure_caption("something_else") == "something_else"


def test_the_smoothed_curve_follows_the_trend_not_the_noise():
    rng = np.random.default_rng(0)
    trend = np.exp(-np.arange(2000) / 500)
    loss = pd.Series(trend * np.exp(rng.normal(0, 0.5, 2000)))  # noise over most of a decade, as the generator's
    smooth = smoothed(loss)
    assert smooth.iloc[0] == pytest.approx(loss.iloc[0])
    assert (
        np.abs(np.log(smooth[200:] / trend[200:])).mean() < 0.15 < 0.3 < np.abs(np.log(loss[200:] / trend[200:])).mean()
    )


def _run_files(tmp_path, frames=9, size=16):
    """A prepared eval split (two suites, two episodes each), its rollout file, loss tables and one figure."""
    rng = np.random.default_rng(0)
    videos = rng.integers(0, 255, (4, frames, size, size, 3), dtype=np.uint8)
    suite = ["libero_goal", "libero_10", "libero_goal", "libero_10"]
    with PreparedWriter(tmp_path / "eval.h5", frames, size, size, {"ee_pos": 3}, fps=16) as writer:
        for e in range(4):
            writer.append(
                PreparedEpisode(
                    videos[e],
                    {"ee_pos": np.zeros((frames, 3))},
                    np.arange(frames),
                    f"task {e}",
                    suite[e],
                    f"t{e}",
                    "x.hdf5",
                    f"demo_{e}",
                    frames,
                    frames,
                )
            )
    indices = np.tile([0, 4, frames - 1], (4, 1))
    write_selection(tmp_path / "keyframes.h5", Selection(indices, np.zeros(4), np.ones(4, bool)), 3, "rdp", 0.2)
    with h5py.File(tmp_path / "rollout.h5", "w") as f:
        f["episode"] = np.arange(4)
        f["keyworld"], f["oracle"] = videos[:, ::-1], videos
        f["gaps"] = f["oracle_gaps"] = np.tile([4, 4], (4, 1))
    curves = {}
    for stage in ("train_vae", "train_gap"):
        curves[stage] = tmp_path / f"{stage}.tsv"  # DVCLive's layout
        pd.DataFrame({"step": [1, 2, 3], "loss": [1.0, 0.5, 0.25]}).to_csv(curves[stage], index=False, sep="\t")
    site = tmp_path / "reports"
    (site / "keyframes").mkdir(parents=True)
    cv2.imwrite(str(site / "keyframes" / "eval_0_frames.png"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "eval.json").write_text(json.dumps(METRICS))
    (tmp_path / "claims.json").write_text(json.dumps(CLAIMS))
    return site, curves


def _write(tmp_path, site, curves, **kwargs):
    return write_index(
        [tmp_path / "eval.json"],
        tmp_path / "claims.json",
        tmp_path / "eval.h5",
        tmp_path / "keyframes.h5",
        tmp_path / "rollout.h5",
        curves,
        site / "keyframes",
        site / "index.html",
        site / "site",
        **kwargs,
    )


def test_the_page_plays_in_a_real_browser(tmp_path):
    site, curves = _run_files(tmp_path)
    summary = _write(tmp_path, site, curves, videos_per_suite=1)
    assert summary == {"videos": 2, "figures": 1, "teaser": True}
    assert sorted(p.name for p in (site / "site").iterdir()) == [
        "libero_10_0.mp4",
        "libero_goal_0.mp4",
        "teaser.gif",
        "training_curves.png",
    ]
    page = (site / "index.html").read_text()
    assert (
        page.index("<h3>libero_10: two steps chained</h3>")
        < page.index("Episode 1: &ldquo;task 1")
        < page.index("<h3>libero_goal: new goals</h3>")
    )
    state = open_in_chromium(site / "index.html", ARTIFACTS / "site_synthetic.png")
    assert [v["src"].rsplit("/", 1)[1].split("#")[0] for v in state["videos"]] == [
        "libero_10_0.mp4",
        "libero_goal_0.mp4",
    ]
    for video in state["videos"]:  # H.264 the browser decodes: playable, 3 panels of 16 px x 4, 9 frames at 16 Hz
        assert video["error"] is None and video["ready"] >= 3 and video["width"] == 3 * 16 * 4, video
        assert video["current"] == pytest.approx(9 / 2 / 16, abs=0.07), video  # opened mid-episode
        assert video["duration"] == pytest.approx(9 / 16, abs=0.07), video
    assert len(state["images"]) == 2 and all(i["complete"] and i["width"] > 0 for i in state["images"]), state
    assert state["page_width"] <= state["window_width"] <= 1400, state  # nothing scrolls sideways at 1400 px
    assert cv2.imread(str(ARTIFACTS / "site_synthetic.png")).shape[1] > 0


def test_a_missing_video_is_caught_by_the_browser_check(tmp_path):
    """The check can fail: a page whose video file is gone reports an error (or never gets ready)."""
    site, curves = _run_files(tmp_path)
    _write(tmp_path, site, curves, videos_per_suite=1)
    (site / "site" / "libero_10_0.mp4").unlink()
    (site / "keyframes" / "eval_0_frames.png").unlink()
    state = open_in_chromium(site / "index.html", ARTIFACTS / "site_broken.png", timeout=10)
    broken = [v for v in state["videos"] if v["src"].split("#")[0].endswith("libero_10_0.mp4")][0]
    assert broken["error"] is not None or broken["ready"] < 3
    assert any(i["width"] == 0 for i in state["images"])
