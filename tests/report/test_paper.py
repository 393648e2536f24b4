"""The paper report from per-variant metrics: table shapes, the quality index, the complexity fit."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from kw.report.paper import write_report
from kw.report.paper_runs import RUNS, VARIANTS
from kw.report.paper_tables import quality_index, tables

SUITES = ("libero_10", "libero_goal")


def test_quality_index_min_max_and_cv_weights():
    table = pd.DataFrame({"a": [10.0, 20.0, 30.0], "b": [1.0, 1.0, 1.0], "c": [0.5, 0.4, 0.3]}, index=["x", "y", "z"])
    index = quality_index(table)
    # column b is constant: weight 0; a normalises to 0, .5, 1 (CV .408); c to 1, .5, 0 (CV .204)
    cv_a, cv_c = np.std([10, 20, 30]) / 20, np.std([0.5, 0.4, 0.3]) / 0.4
    assert index["x"] == pytest.approx(cv_c / (cv_a + cv_c))
    assert index["y"] == pytest.approx(0.5)
    assert index["z"] == pytest.approx(cv_a / (cv_a + cv_c))


def _fake_runs(root, rng):
    for v in VARIANTS:
        out = root / RUNS / v.name
        out.mkdir(parents=True)
        k = {"keyworld-10": 9, "keyworld-20": 17, "keyworld-40": 33, "uniform-20": 17, "frame-to-frame": 81}[v.name]
        metrics = {
            "keyframes": k,
            "episodes": 4,
            "time_generate": k * 0.1,
            "time_gap": 0.01,
            "time_interpolate": 0.05,
            "time_total": k * 0.1 + 0.06,
            "gap_rmse": 2.0,
            "judge_gt_correct": 1.0,
        }
        for row in ("keyworld", "oracle", "static"):
            for q in ("psnr", "ssim", "object_accuracy"):
                metrics[f"{row}/{q}"] = float(rng.uniform(0.2, 30))
                for s in SUITES:
                    metrics[f"{row}/{s}/{q}"] = float(rng.uniform(0.2, 30))
        for s in SUITES:
            metrics[f"{s}/gap_rmse"] = 2.0
        (out / "eval.json").write_text(json.dumps(metrics))
        pd.DataFrame(
            {
                "episode": range(4),
                "suite": [SUITES[i % 2] for i in range(4)],
                "state_change": [1.0, 2.0, 3.0, 4.0],
                "keyworld/psnr": rng.uniform(15, 25, 4),
                "keyworld/ssim": rng.uniform(0.5, 0.9, 4),
            }
        ).to_csv(out / "episodes.csv", index=False)


def test_report_has_every_table(tmp_path):
    _fake_runs(tmp_path, np.random.default_rng(0))
    (tmp_path / "params.yaml").write_text("profile: tiny\n")
    readme = write_report(tmp_path).read_text()
    for caption in ("Table 1", "Table 2", "Table 3", "Figure 4", "Appendix E", "Figure 3 (psnr)", "profile `tiny`"):
        assert caption in readme
    assert (tmp_path / "reports" / "paper" / "figure4_density.png").is_file()
    assert (tmp_path / "reports" / "paper" / "figure3_ssim.csv").is_file()


def test_table1_speedup_is_relative_to_frame_to_frame(tmp_path):
    _fake_runs(tmp_path, np.random.default_rng(1))
    from kw.report.paper_runs import load_runs

    t = tables(load_runs(tmp_path / RUNS))["table1_time"]
    assert t.loc["frame-to-frame", "speed-up vs frame-to-frame"] == pytest.approx(1.0)
    assert t.loc["keyworld-20", "speed-up vs frame-to-frame"] == pytest.approx((8.1 + 0.06) / (1.7 + 0.06))


def test_times_from_another_machine_are_not_compared(tmp_path):
    from kw.report.paper_runs import load_runs
    from kw.report.paper_tables import timed_alike, verdicts

    _fake_runs(tmp_path, np.random.default_rng(3))
    other = "x86_64, Other CPU, 16 cores, CPU (AVX2 kernels)"
    for name in ("keyworld-40", "uniform-20"):  # collected later, on another machine
        (tmp_path / RUNS / name / "provenance.json").write_text(json.dumps({"timed_on": other}))
    runs = load_runs(tmp_path / RUNS)
    t = tables(runs)
    table1 = t["table1_time"]
    assert table1.loc["keyworld-20", "speed-up vs frame-to-frame"] == pytest.approx((8.1 + 0.06) / (1.7 + 0.06))
    assert np.isnan(table1.loc["keyworld-40", "speed-up vs frame-to-frame"])
    assert np.isnan(table1.loc["uniform-20", "speed-up vs frame-to-frame"])
    assert table1.loc["keyworld-40", "timed on"] == other and table1.loc["keyworld-20", "timed on"] == "not recorded"
    fig4 = t["figure4_density"]
    assert np.isnan(fig4.loc["keyworld-40", "total time (s)"])
    assert fig4.loc["keyworld-10", "total time (s)"] == pytest.approx(0.96)
    assert not fig4["quality index"].isna().any()  # quality does not depend on the machine
    metrics = {name: run["metrics"] for name, run in runs.items()}
    assert "x faster" in verdicts(metrics, timed_alike(runs))[0]
    runs["keyworld-20"]["timed_on"] = other
    assert verdicts(metrics, timed_alike(runs))[0].endswith(
        "Their speeds are not compared: they were timed on different machines."
    )
    (tmp_path / "params.yaml").write_text("profile: tiny\n")
    readme = write_report(tmp_path).read_text()
    assert (
        f"**Times come from more than one machine**: keyworld-40, uniform-20 on {other}, the others on one "
        "machine not recorded (they ran before machines were). Speed-ups and Figure 4's bars are shown only for "
        "frame-to-frame, keyworld-10, keyworld-20."
    ) in readme


def test_the_claims_are_stated_whichever_way_they_fall():
    from kw.report.paper_tables import verdicts

    def run(ssim, acc, psnr, total, per_suite_ssim, placed=0.1):
        m = {
            "keyworld/ssim": ssim,
            "keyworld/object_accuracy": acc,
            "keyworld/placement_accuracy": placed,
            "keyworld/psnr": psnr,
            "time_total": total,
            "static/psnr": 15.0,
            "static/ssim": 0.8,
        }
        for s, v in zip(SUITES, per_suite_ssim):
            m.update({f"keyworld/{s}/ssim": v, f"keyworld/{s}/object_accuracy": acc, f"keyworld/{s}/psnr": psnr})
            m[f"keyworld/{s}/placement_accuracy"] = placed
        return m

    kw20 = run(0.70, 0.25, 16.0, 0.5, [0.72, 0.60], placed=0.15)
    f2f = run(0.65, 0.25, 17.0, 1.0, [0.66, 0.64])
    uni = run(0.71, 0.50, 15.5, 0.45, [0.70, 0.72])
    said = verdicts({"keyworld-20": kw20, "frame-to-frame": f2f, "uniform-20": uni})
    assert said[0].startswith(
        "KeyWorld-20 against frame-to-frame: SSIM 0.700 vs 0.650: higher (higher in 1 of 2 "
        "suites); object accuracy 0.250 vs 0.250: equal (higher in 0 of 2 suites); placement 0.150 vs 0.100: "
        "higher (higher in 2 of 2 suites); PSNR 16.000 vs 17.000: lower"
    )
    assert "2.00x faster (0.500 s vs 1.000 s per episode)" in said[0]
    assert said[1] == (
        "RDP (KeyWorld-20) against Uniform-20: PSNR 16.000 vs 15.500: higher (higher in 2 of 2 "
        "suites); SSIM 0.700 vs 0.710: lower (higher in 1 of 2 suites); object accuracy 0.250 vs "
        "0.500: lower (higher in 0 of 2 suites)."
    )
    assert said[2] == (
        "KeyWorld-20 against the first frame repeated (static): PSNR 16.00 vs 15.00 dB, SSIM 0.700 vs 0.800."
    )
    slow = verdicts({"keyworld-20": kw20, "frame-to-frame": run(0.6, 0.0, 15.0, 0.25, [0.6, 0.6])})
    assert "0.50x slower" in slow[0] and len(slow) == 2


def test_frame_strips_name_their_rows_and_number_frames_within_each_row():
    from kw.report.paper import labelled_rows
    from kw.visual.sheets import contact_sheet

    first, second = np.zeros((21, 16, 16, 3), np.uint8), np.full((21, 16, 16, 3), 255, np.uint8)
    strip = labelled_rows([first, second], ["ground truth", "keyworld-20"])
    alone = contact_sheet(second, [np.arange(0, 21, 10)])  # its own sheet: tiles numbered 0, 10, 20
    margin = strip.shape[1] - alone.shape[1]
    assert margin > 0 and strip.shape[0] == 2 * alone.shape[0]
    np.testing.assert_array_equal(strip[alone.shape[0] :, margin:], alone)  # row 2 reads 0, 10, 20 (not 21, 31, 41)
    assert (strip[:, :margin] < 128).any()  # the names are written in the margin
    assert not np.array_equal(strip[: alone.shape[0], :margin], strip[alone.shape[0] :, :margin])  # two names


def test_the_paper_page_shows_every_variant_side_by_side_in_a_browser(tmp_path):
    from conftest import ARTIFACTS, open_in_chromium
    from kw.data.prepared_split import PreparedEpisode, PreparedWriter
    from kw.report.paper import PAGE_VARIANTS

    rng = np.random.default_rng(2)
    _fake_runs(tmp_path, rng)
    (tmp_path / "params.yaml").write_text("profile: tiny\n")
    truth = rng.integers(0, 255, (2, 9, 16, 16, 3), dtype=np.uint8)
    (tmp_path / "data" / "prepared").mkdir(parents=True)
    with PreparedWriter(tmp_path / "data" / "prepared" / "eval.h5", 9, 16, 16, {"ee_pos": 3}, fps=16) as writer:
        for e in range(2):
            writer.append(
                PreparedEpisode(
                    truth[e],
                    {"ee_pos": np.zeros((9, 3))},
                    np.arange(9),
                    f"task {e}",
                    SUITES[e],
                    "t",
                    "x.hdf5",
                    f"demo_{e}",
                    9,
                    9,
                )
            )
    for name in PAGE_VARIANTS:
        np.savez_compressed(
            tmp_path / RUNS / name / "videos.npz",
            keyworld=truth[:, ::-1],
            oracle=truth,
            gaps=np.tile([4, 4], (2, 1)),
            episode=np.arange(2),
        )
    write_report(tmp_path)
    page = (tmp_path / "reports" / "paper" / "index.html").read_text()
    assert "Rollouts: ground truth | keyworld-20 | oracle key frames | frame-to-frame | uniform-20" in page
    assert "Table 1" in page and page.count("<video") == 2
    state = open_in_chromium(tmp_path / "reports" / "paper" / "index.html", ARTIFACTS / "paper_synthetic.png")
    assert all(v["error"] is None and v["ready"] >= 3 and v["width"] == 5 * 16 * 2 for v in state["videos"]), state
    assert state["images"] and all(i["complete"] and i["width"] > 0 for i in state["images"]), state


def test_figure4_has_one_quality_index_per_test_set(tmp_path):
    """The paper draws Figure 4 per suite: each suite's index is computed from that suite's columns alone."""
    from kw.report.paper_runs import load_runs

    _fake_runs(tmp_path, np.random.default_rng(3))
    t = tables(load_runs(tmp_path / RUNS))
    fig4, raw = t["figure4_density"], t["figure4_raw"]
    for s in SUITES:
        expected = quality_index(raw[[c for c in raw.columns if c.endswith(f" {s}")]])
        assert list(fig4[f"quality index {s}"]) == pytest.approx(list(expected))
    assert list(fig4["quality index"]) == pytest.approx(list(quality_index(raw)))
    assert list(fig4.index) == ["keyworld-10", "keyworld-20", "keyworld-40", "frame-to-frame"]


def test_claims_carry_paired_intervals_and_say_when_they_are_not_significant():
    from kw.report.paper_tables import claims_table

    episodes = np.arange(20)
    suite = ["libero_10"] * 10 + ["libero_90_heldin"] * 10
    base = np.random.default_rng(2).normal(16, 1, 20)

    def run(psnr, **rows):
        return {"episodes": pd.DataFrame({"episode": episodes, "suite": suite, "keyworld/psnr": psnr, **rows})}

    noise = np.random.default_rng(3).normal(0, 1, 20)
    runs = {
        "keyworld-20": run(base + 1.0, **{"static/psnr": base}),  # +1 dB on every episode: significant
        "frame-to-frame": run(base + noise),
    }  # noise around KeyWorld-20 - 1: the pairing sees through it
    claims = claims_table(runs)
    text = claims["difference [95% interval]"]
    assert text["held-out suites: keyworld-20 - static, psnr"] == "+1.00 [1.00, 1.00]"
    assert "libero_90_heldin: keyworld-20 - static, psnr" in text  # the seen-task suite is its own group
    assert claims.loc["held-out suites: keyworld-20 - static, psnr", "episodes"] == 10
    f2f = text["held-out suites: keyworld-20 - frame-to-frame, psnr"]
    assert f2f.startswith(f"{1.0 - noise[:10].mean():+.2f} [")
    tie = claims_table({"keyworld-20": run(base), "frame-to-frame": run(base + noise)})
    assert tie["difference [95% interval]"]["held-out suites: keyworld-20 - frame-to-frame, psnr"].endswith(
        "not significant"
    )


def test_the_report_shows_the_counted_table1_beside_the_measured_one(tmp_path):
    import shutil

    from kw.report.paper_tables import PAPER_SCALE

    _fake_runs(tmp_path, np.random.default_rng(4))
    (tmp_path / "params.yaml").write_text("profile: tiny\n")
    (tmp_path / PAPER_SCALE).parent.mkdir(parents=True)
    shutil.copy(Path(__file__).resolve().parents[2] / PAPER_SCALE, tmp_path / PAPER_SCALE)
    readme = write_report(tmp_path).read_text()
    assert "Table 1 at paper shape, counted (not timed)" in readme
    row = next(
        [c.strip() for c in line.strip("|").split("|")]
        for line in readme.splitlines()
        if line.split("|")[1:2] and line.split("|")[1].strip() == "KeyWorld-20"
    )
    assert "5.680" in row  # the paper's measured speed-up beside the counted one


def test_variants_from_another_pipeline_are_left_out_of_every_table_and_figure(tmp_path):
    """KeyWorld-20 and frame-to-frame recorded the commit they ran from, the other three did not (older runs):
    the report shows the two, names the three as left out, and keeps no figure of theirs from an earlier write."""
    import subprocess

    _fake_runs(tmp_path, np.random.default_rng(3))
    (tmp_path / "params.yaml").write_text("profile: tiny\n")
    (tmp_path / "dvc.yaml").write_text("stages: {}\n")
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(git + ["init", "-q"], cwd=tmp_path, check=True)
    subprocess.run(git + ["add", "params.yaml", "dvc.yaml"], cwd=tmp_path, check=True)
    subprocess.run(git + ["commit", "-qm", "x"], cwd=tmp_path, check=True)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=tmp_path, capture_output=True, text=True).stdout.strip()
    for name in ("keyworld-20", "frame-to-frame"):
        (tmp_path / RUNS / name / "provenance.json").write_text(json.dumps({"baseline": head}))
    stale = tmp_path / "reports" / "paper" / "figure3_psnr.png"  # of an earlier report that showed uniform-20
    stale.write_bytes(b"old")
    readme = write_report(tmp_path).read_text()
    assert "Variants: frame-to-frame, keyworld-20." in readme
    assert "**Left out: keyworld-10, keyworld-40, uniform-20**, which ran before commits were recorded" in readme
    assert "Table 3" not in readme and "Figure 3" not in readme and not stale.exists()
    assert "uniform-20" not in readme.split("Left out")[1].split("\n", 1)[1]  # in no table below that line
