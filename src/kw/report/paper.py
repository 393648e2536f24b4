"""``reports/paper/``: the paper's tables, figures and videos, rendered from the variants' results.

:func:`write_report` writes ``README.md`` (markdown tables through pandas' ``to_markdown``) with PNG figures
(Figure 3, Figure 4, frame strips) and ``index.html`` (the same tables and claims, and videos of ground truth |
KeyWorld-20 | oracle key frames | frame-to-frame | Uniform-20). Each table says which profile and machine produced
it. The runs come from :mod:`kw.report.paper_runs` (only those that ran KeyWorld-20's pipeline; the report names
the others and why they are left out), the tables from :mod:`kw.report.paper_tables`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np
import pandas as pd

from kw.report.conclusion import Finding
from kw.report.paper_runs import RUNS, STRIPS, comparable_runs, load_runs, machine
from kw.report.paper_tables import complexity_gain, counted_table1, tables, timed_alike, timed_on_label, verdicts

PAGE_VARIANTS = ("keyworld-20", "frame-to-frame", "uniform-20")  # the videos' panels after the ground truth
OWN_FIGURES = ("figure3_*.png", "figure3_*.csv", "figure4_density.png", "strip_*.png")


def markdown(df: pd.DataFrame, digits: int = 3) -> str:
    """A table as GitHub markdown: floats to ``digits`` places, ``-`` where a value is missing."""
    shown = df.apply(
        lambda col: col.map(
            lambda x: (
                "-"
                if x is None or (isinstance(x, float) and np.isnan(x))
                else (f"{x:.{digits}f}" if isinstance(x, (float, np.floating)) else x)
            )
        )
    )
    return shown.to_markdown(disable_numparse=True)


def write_report(repo: str | Path = ".", out_dir: str | Path = "reports/paper") -> Path:
    """Markdown + PNGs from ``reports/paper/runs``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    repo, out_dir = Path(repo), Path(repo) / out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    runs, where_from = comparable_runs(repo, load_runs(repo / RUNS))
    if not runs:
        raise FileNotFoundError(f"{repo / RUNS}: no runs (make paper runs them first)")
    remakes_strips = any((repo / RUNS / n / "videos.npz").is_file() for n in runs)
    for pattern in OWN_FIGURES:  # remade below where their variants are shown; none outlives a left-out variant
        if pattern.startswith("strip_") and not remakes_strips:
            continue  # their videos are not here (git-ignored: a fresh clone): the strips stay as they were made
        for stale in out_dir.glob(pattern):
            stale.unlink()
    info = (
        json.loads((repo / RUNS / "machine.json").read_text())
        if (repo / RUNS / "machine.json").is_file()
        else machine(repo)
    )
    where = f"profile `{info['profile']}`, {info['machine']}, device {info['device']}"
    t = tables(runs)
    counted = counted_table1(repo)
    if counted is not None:
        t["table1_counted"] = counted
    origin = " ".join(where_from)
    alike = timed_alike(runs)
    if not all(alike.values()):  # name the machines: times from two of them are not compared
        elsewhere = [n for n, same in alike.items() if not same]
        here = [n for n, same in alike.items() if same]
        origin += (
            f" **Times come from more than one machine**: {', '.join(elsewhere)} on "
            f"{'; '.join(sorted({timed_on_label(runs[n]) for n in elsewhere}))}, the others on "
            f"{runs[here[0]].get('timed_on') or 'one machine not recorded (they ran before machines were)'}. "
            "Speed-ups and Figure 4's bars are shown only for "
            f"{', '.join(here)}."
        )
    lines = [
        "# KeyWorld: the paper's tables, reproduced",
        "",
        f"Produced by: {where}. Variants: " + ", ".join(runs) + ". " + origin,
        "",
    ]
    claims = verdicts({name: r["metrics"] for name, r in runs.items()}, alike, t.get("claims_intervals"))
    if claims:
        lines += ["## The paper's claims at this scale", ""] + [f"- {c}" for c in claims] + [""]
    captions = {
        "table1_time": "Table 1: inference time per episode by component (warm-up excluded)",
        "table2_quality": "Table 2: quality per suite (PSNR dB, SSIM, object-level accuracy by the "
        "automated judge); reference rows need no generator",
        "table3_rdp_vs_uniform": "Table 3: motion-aware (RDP) vs Uniform key frames at 20%",
        "figure4_density": "Figure 4: cost and CV-weighted normalised quality index per key-frame density "
        "(overall and per test set, as the paper draws it)",
        "figure4_raw": "Figure 4 raw data (KeyWorld rows)",
        "appendixE_gap_rmse": "Appendix E: gap estimator RMSE (frames) on true key frames",
        "table1_counted": "Table 1 at paper shape, counted (not timed): FLOPs per episode of the full "
        "profile's models on fake tensors (benchmarks/paper_scale.py), beside the paper's "
        "measured speed-ups",
        "claims_intervals": "The comparisons above with paired bootstrap 95% intervals over episodes "
        '("not significant" where the interval holds 0)',
    }
    for key, df in t.items():
        stamp = [] if key == "table1_counted" else [f"_{where}_", ""]  # counted, not run on this machine
        lines += [f"## {captions[key]}", "", *stamp, markdown(df), ""]
    judge = next(iter(runs.values()))["metrics"].get("judge_gt_correct")
    if judge is not None:
        lines += [
            f"Judge accuracy on ground-truth videos: {judge:.3f} (the object-level accuracy above is read "
            "by this judge).",
            "",
        ]
    if "figure4_density" in t:
        d = t["figure4_density"]
        panels = [c for c in d.columns if c.startswith("quality index ")] or ["quality index"]
        fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 3.2), squeeze=False)
        ticks = [
            n.replace("keyworld-", "").replace("frame-to-frame", "f2f") + ("%" if n.startswith("keyworld") else "")
            for n in d.index
        ]  # key-frame share of the 81 frames
        for ax, col in zip(axes[0], panels):
            ax.bar(ticks, d["total time (s)"], color="#9db4d6")
            for tick, seconds in zip(ticks, d["total time (s)"]):
                if np.isnan(seconds):  # timed on another machine than frame-to-frame (the report says which)
                    ax.text(tick, 0, "timed\nelsewhere", ha="center", va="bottom", fontsize=6, color="#555")
            ax.set_ylabel("time per episode (s)", fontsize=8)
            ax.tick_params(labelsize=7)
            twin = ax.twinx()
            twin.plot(ticks, d[col], "o-", color="#c0392b")
            twin.set_ylim(-0.05, 1.05)
            twin.tick_params(labelsize=7)
            ax.set_title(col.replace("quality index ", "") if col != "quality index" else "all suites", fontsize=9)
        fig.suptitle(
            f"cost (bars) and quality index (line) per density, one panel per test set ({info['profile']})", fontsize=9
        )
        fig.tight_layout()
        fig.savefig(out_dir / "figure4_density.png", dpi=100, metadata={"Software": None})
        plt.close(fig)
        lines += ["![Figure 4](figure4_density.png)", ""]
    if {"keyworld-20", "uniform-20"} <= set(runs):
        for metric in ("psnr", "ssim"):
            g = complexity_gain(runs, metric)
            slope, intercept = np.polyfit(g["state_change"], g["gain"], 1) if len(g) > 1 else (np.nan, np.nan)
            fig, ax = plt.subplots(figsize=(5, 3.5))
            ax.scatter(g["state_change"], g["gain"], s=12)
            xs = np.linspace(g["state_change"].min(), g["state_change"].max(), 10)
            ax.plot(xs, slope * xs + intercept, "r-", lw=1)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_xlabel("trajectory complexity (cumulative |d state|, z-scored)")
            ax.set_ylabel(f"{metric} gain, RDP - Uniform")
            fig.tight_layout()
            fig.savefig(out_dir / f"figure3_{metric}.png", dpi=100, metadata={"Software": None})
            plt.close(fig)
            g.to_csv(out_dir / f"figure3_{metric}.csv", index=False, float_format="%.6g")
            lines += [
                f"## Figure 3 ({metric}): gain against trajectory complexity",
                "",
                f"Least-squares trend: gain = {slope:.4g} x complexity + {intercept:.4g} "
                f"({len(g)} episodes; data in `figure3_{metric}.csv`).",
                "",
                f"![Figure 3 {metric}](figure3_{metric}.png)",
                "",
            ]
    strips = _frame_strips(repo, runs, out_dir) if remakes_strips else sorted(out_dir.glob("strip_*.png"))
    if strips:
        lines += [
            "## Frame strips (rows: ground truth, then each variant, named on the left; every 10th frame, "
            "numbered 0-80)",
            "",
        ]
        lines += [f"![{p.stem}]({p.name})" for p in strips] + [""]
    (out_dir / "README.md").write_text("\n".join(lines) + "\n")
    write_page(repo, out_dir, runs, t, captions, claims, f"{where}. {origin}")
    return out_dir / "README.md"


def write_page(
    repo: Path,
    out_dir: Path,
    runs: Dict[str, dict],
    t: Dict[str, pd.DataFrame],
    captions: Dict[str, str],
    claims: Sequence[str],
    where: str,
) -> Path:
    """``out_dir/index.html``: the report's tables, claims and figures, and for the episodes every variant kept,
    videos of ground truth | KeyWorld-20 | oracle key frames | frame-to-frame | Uniform-20 (``out_dir/videos/``),
    KeyWorld-20's key frames marked on the timeline."""
    from kw.data.prepared_split import PreparedDataset
    from kw.io import atomic_path
    from kw.report.site import Clip, render
    from kw.visual.video import labelled_panels, write_h264

    names = [n for n in PAGE_VARIANTS if n in runs and (repo / RUNS / n / "videos.npz").is_file()]
    clips: List[Clip] = []
    labels = ["ground truth"]
    if names and (repo / "data" / "prepared" / "eval.h5").is_file():
        videos = {n: dict(np.load(repo / RUNS / n / "videos.npz")) for n in names}
        first = videos[names[0]]
        labels += names[:1] + (["oracle key frames"] if "oracle" in first else []) + names[1:]
        shared = [int(e) for e in first["episode"] if all(int(e) in v["episode"] for v in videos.values())]
        with (
            atomic_path(out_dir / "videos", is_dir=True) as tmp,
            PreparedDataset(repo / "data" / "prepared" / "eval.h5") as ds,
        ):
            suite_of, instructions = ds.column("suite"), ds.column("instruction")
            for e in shared:
                rows = {n: int(np.flatnonzero(v["episode"] == e)[0]) for n, v in videos.items()}
                panels = [ds.frames(e)]
                for n in names:
                    panels.append(videos[n]["keyworld"][rows[n]])
                    if n == names[0] and "oracle" in first:
                        panels.append(first["oracle"][rows[n]])
                gaps = first.get("gaps")
                marks = None if gaps is None else np.concatenate([[0], np.cumsum(gaps[rows[names[0]]])])
                ticks = [None] * len(panels)
                ticks[1] = marks  # KeyWorld-20's key frames, under its own panel
                name = f"episode_{e}.mp4"
                write_h264(tmp / name, labelled_panels(panels, labels, keyframes=ticks), ds.fps)
                clips.append(
                    Clip(f"videos/{name}", suite_of[e], e, instructions[e], start_s=len(panels[0]) / 2 / ds.fps)
                )
    clips.sort(key=lambda c: (c.suite, c.episode))
    figures = [p.name for p in sorted(out_dir.glob("*.png"))]
    figure_captions = {
        "figure4_density": "Figure 4: cost (bars) and quality index (line) per key-frame density.",
        "figure3_psnr": "Figure 3: PSNR gain of RDP over Uniform key frames against trajectory "
        "complexity, with its least-squares line.",
        "figure3_ssim": "Figure 3: the same for SSIM.",
        **{f"strip_{i}": f"Frame strip {i}: ground truth, then each variant; every 10th frame." for i in range(STRIPS)},
    }
    page = render(
        "KeyWorld: the paper's tables, reproduced",
        f"Produced by: {where}",
        [Finding("", c) for c in claims],
        None,
        clips,
        None,
        None,
        (),
        figures,
        clips_heading="Rollouts: " + " | ".join(labels),
        tables=[(captions[k], df) for k, df in t.items()],
        figures_heading="Figures and frame strips",
        captions=figure_captions,
    )
    with atomic_path(out_dir / "index.html") as tmp:
        Path(tmp).write_text(page)
    return out_dir / "index.html"


def labelled_rows(videos: Sequence[np.ndarray], names: Sequence[str], step: int = 10) -> np.ndarray:
    """One BGR image: row ``r`` shows every ``step``-th frame of ``videos[r]`` (each ``(F, H, W, 3) uint8``), each
    tile numbered with its frame index in that video (0..F-1), and ``names[r]`` in a margin on the left."""
    import cv2

    from kw.visual.sheets import contact_sheet

    rows = [contact_sheet(v, [np.arange(0, len(v), step)]) for v in videos]
    font = cv2.FONT_HERSHEY_SIMPLEX
    margin = 8 + max(cv2.getTextSize(n, font, 0.45, 1)[0][0] for n in names)
    out = []
    for name, row in zip(names, rows):
        band = np.full((row.shape[0], margin, 3), 255, np.uint8)
        cv2.putText(band, name, (4, row.shape[0] // 2 + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        out.append(np.concatenate([band, row], axis=1))
    return np.concatenate(out, axis=0)


def _frame_strips(repo: Path, runs: Dict[str, dict], out_dir: Path) -> List[Path]:
    import cv2

    from kw.data.prepared_split import PreparedDataset

    order = [
        n
        for n in ("keyworld-20", "uniform-20", "frame-to-frame")
        if n in runs and (repo / RUNS / n / "videos.npz").is_file()
    ]
    if not order or not (repo / "data" / "prepared" / "eval.h5").is_file():
        return []
    videos = {n: np.load(repo / RUNS / n / "videos.npz") for n in order}
    paths = []
    with PreparedDataset(repo / "data" / "prepared" / "eval.h5") as ds:
        for i, e in enumerate(videos[order[0]]["episode"][:STRIPS]):
            rows = [ds.frames(int(e))] + [videos[n]["keyworld"][i] for n in order]
            path = out_dir / f"strip_{i}.png"
            cv2.imwrite(str(path), labelled_rows(rows, ["ground truth", *order]))
            paths.append(path)
    return paths
