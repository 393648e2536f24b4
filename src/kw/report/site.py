"""The report a person opens in a browser: ``reports/index.html`` for one run (the ``report`` stage).

The page says what to look at first: the run's findings (:mod:`kw.report.conclusion`) and one table of methods
against suites (:mod:`kw.report.run_summary`), then side-by-side videos (ground truth | KeyWorld | oracle key
frames, each panel with a timeline of its own key frames) for a few episodes of each suite, inference time by
component, the training curves (smoothed, raw faint behind), the detailed tables folded, and the key-frame figures
with captions.

Files, relative to the page's folder (``reports/``): ``index.html``; ``site/<suite>_<n>.mp4`` (H.264 yuv420p, what
browsers play, ``kw.visual.video``), ``site/teaser.gif`` (one episode as an animated GIF, for the README) and
``site/training_curves.png``, written by this module; the key-frame figures are linked where the ``keyframes``
stage wrote them (``keyframes/*.png``), not copied. Nothing on the page is fetched from the network. Videos and
frames: ``(F, H, W, 3) uint8`` RGB, upright.
"""

from __future__ import annotations

import html
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Mapping, Sequence

import numpy as np
import pandas as pd

from kw.data.prepared_split import is_heldin
from kw.report.conclusion import Finding, as_html, conclusion
from kw.report.run_summary import comparison_table, diagnostics_table, quality_table, suite_label, timing_table

STYLE = """body{font-family:sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;color:#222;line-height:1.4}
table{border-collapse:collapse;margin:0.5em 0 1.5em;display:block;max-width:100%;overflow-x:auto}
td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}th{background:#f3f3f3}td{white-space:nowrap}
figure{display:inline-block;margin:0 1em 1em 0;vertical-align:top;max-width:100%}
figcaption{font-size:0.85em;max-width:780px}img.figure,video{max-width:100%}ul.conclusion{font-size:1.05em;max-width:860px}"""
TEASER = "teaser.gif"
SMOOTHING = 0.02  # the training curves' exponential smoothing weight per step (about 50 steps)


def episodes_per_suite(suite_of: Sequence[str], count: int) -> Dict[str, List[int]]:
    """The first ``count`` positions of each suite in ``suite_of`` (one suite name per episode), suites sorted."""
    out: Dict[str, List[int]] = {}
    for i, s in enumerate(suite_of):
        picked = out.setdefault(s, [])
        if len(picked) < count:
            picked.append(i)
    return dict(sorted(out.items()))


def smoothed(loss: pd.Series, weight: float = SMOOTHING) -> pd.Series:
    """The exponential moving average a training curve is read by (bias-corrected from the first step), of the
    log of a positive loss (what a log-scale plot shows: a geometric mean, not pulled up by the noise's spikes)."""
    if (loss > 0).all():
        return np.exp(np.log(loss).ewm(alpha=weight, adjust=True).mean())
    return loss.ewm(alpha=weight, adjust=True).mean()


def training_curves(curves: Mapping[str, pd.DataFrame], path: str | Path) -> None:
    """One panel per training stage: loss (log scale) against step from each stage's ``step``/``loss`` table,
    smoothed in bold over the raw values in faint."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, max(len(curves), 1), figsize=(3.2 * max(len(curves), 1), 2.6), squeeze=False)
    for ax, (name, table) in zip(axes[0], curves.items()):
        if len(table):
            ax.plot(table["step"], table["loss"], lw=0.6, color="C0", alpha=0.25, label="raw")
            ax.plot(table["step"], smoothed(table["loss"]), lw=1.4, color="C0", label="smoothed")
            if (table["loss"] > 0).all():
                ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("loss", fontsize=8)
    axes[0][0].legend(fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})  # no version stamp: same data, same bytes
    plt.close(fig)


def figure_caption(stem: str) -> str:
    """What a key-frame figure shows, from its file name (``<split>_<i>_{frames,trajectory}``)."""
    match = re.fullmatch(r"(train|eval)_(\d+)_(frames|trajectory)", stem)
    if not match:
        return stem
    split, i, kind = match.groups()
    episode = f"{'training' if split == 'train' else 'evaluation'} episode {i}"
    if kind == "frames":
        return f"The key frames of {episode}: RDP's on the first row, Uniform's on the second (frame numbers printed)."
    return (
        f"The normalised robot state of {episode} over its 81 frames, with RDP's (top) and Uniform's (bottom) "
        "key frames."
    )


@dataclass(frozen=True)
class Clip:
    """One side-by-side video on the page: its file (relative to the page) and what it shows."""

    src: str
    suite: str
    episode: int
    instruction: str
    start_s: float = 0.0  # where the video is shown first (a media fragment: all panels differ mid-episode)


def _table_html(table: pd.DataFrame, digits: int = 3) -> str:
    return table.to_html(float_format=lambda x: f"{x:.{digits}f}", na_rep="n/a", border=0)


def render(
    title: str,
    stamp: str,
    findings: Sequence[Finding],
    comparison: pd.DataFrame | None,
    clips: Sequence[Clip],
    timing: pd.DataFrame | None,
    curves: str | None,
    details: Sequence[tuple],
    figures: Sequence[str],
    notes: Sequence[str] = (),
    clips_heading: str = "Rollouts: ground truth | KeyWorld | oracle key frames",
    tables: Sequence[tuple] = (),
    figures_heading: str = "Key-frame figures",
    captions: Mapping[str, str] | None = None,
    links: Sequence[tuple] = (),
) -> str:
    """The page's HTML, in reading order: the title, the findings (:mod:`kw.report.conclusion`), the stamp and
    ``links`` (``(text, href)``), then the rest. ``tables``: ``(heading, DataFrame)`` shown after the comparison;
    ``details``: the same, shown folded; ``curves``: the training-curve image; ``clips``: the videos, grouped by
    suite in the given order; ``figures``: image paths (relative to the page), captioned by ``captions[stem]`` or
    :func:`figure_caption`."""
    e = html.escape
    out = [
        "<!doctype html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        f"<style>{STYLE}</style></head><body>",
        f"<h1>{e(title)}</h1>",
    ]
    if findings:
        out.append(as_html(findings))
    out.append(f"<p><small>{e(stamp)}</small></p>")
    if links:
        out.append("<p>" + " &middot; ".join(f'<a href="{e(href)}">{e(text)}</a>' for text, href in links) + "</p>")
    if comparison is None:
        out += [f"<p>{e(n)}</p>" for n in notes]
    if comparison is not None:
        out += [
            "<h2>Methods against suites</h2>",
            "<p>Each cell: PSNR (dB) / SSIM / object accuracy, over frames "
            "1-80 (frame 0 is given); - where a method does not apply.</p>",
            comparison.to_html(border=0),
        ]
        out += [f"<p>{e(n)}</p>" for n in notes]
    for heading, table in tables:
        out += [f"<h2>{e(heading)}</h2>", _table_html(table)]
    if clips:
        out += [
            f"<h2>{e(clips_heading)}</h2>",
            "<p>Over each panel its key frames are red ticks (ground truth: RDP's choice; KeyWorld: its generated "
            "key frames at its predicted gaps; oracle: the true key frames at the predicted gaps); the black "
            "cursor is the frame on screen. Each video opens mid-episode.</p>",
        ]
        for suite in dict.fromkeys(c.suite for c in clips):
            out.append(f"<h3>{e(suite_label(suite))}</h3>")
            for c in (c for c in clips if c.suite == suite):
                out += [
                    f'<figure><video src="{e(c.src)}#t={c.start_s:.2f}" controls muted loop playsinline '
                    'preload="auto"></video>',
                    f"<figcaption>Episode {c.episode}: &ldquo;{e(c.instruction)}&rdquo;</figcaption></figure>",
                ]
    if timing is not None:
        out += ["<h2>Inference time per episode</h2>", _table_html(timing)]
    if curves:
        out += [
            "<h2>Training curves</h2>",
            f'<figure><img class="figure" src="{e(curves)}" alt="training curves"><figcaption>Loss against '
            "optimizer step for each training stage (log scale): smoothed in bold, every step faint behind."
            "</figcaption></figure>",
        ]
    if details:
        out.append("<h2>Details</h2>")
        for heading, table in details:
            out += [f"<details><summary>{e(heading)}</summary>", _table_html(table), "</details>"]
    if figures:
        out.append(f"<h2>{e(figures_heading)}</h2>")
        caption = lambda stem: (captions or {}).get(stem) or figure_caption(stem)  # noqa: E731
        out += [
            f'<figure><img class="figure" src="{e(f)}" alt="{e(Path(f).stem)}">'
            f"<figcaption>{e(caption(Path(f).stem))}</figcaption></figure>"
            for f in figures
        ]
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def provenance(repo: str | Path) -> str:
    """Where the run comes from, for the page's stamp: the commit (short hash and date; ``+ changes`` when the
    working tree differs, as under ``dvc exp run -S``) and the machine (``kw.report.paper_runs.timed_on``)."""
    import subprocess

    from kw.report.paper_runs import machine, timed_on

    def git(*args: str) -> str:
        done = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True)
        return done.stdout.strip() if done.returncode == 0 else ""

    commit = git("log", "-1", "--format=%h (%cs)") or "no git commit"
    changed = " + changes" if git("status", "--porcelain", "--untracked-files=no") else ""
    return f"commit {commit}{changed}; {timed_on(machine(repo))}"


def _ticks(rollout, row: int, true_indices: np.ndarray) -> list:
    """Each panel's key frames: RDP's on the ground truth, then KeyWorld's and the oracle's at their predicted
    gaps (``gaps``, ``oracle_gaps`` of the rollout file's ``row``)."""

    def positions(name):
        return np.concatenate([[0], np.cumsum(rollout[name][row])]) if name in rollout else None

    return [true_indices, positions("gaps"), positions("oracle_gaps")]


def write_index(
    metrics_paths: Sequence[str | Path],
    claims_path: str | Path | None,
    prepared_eval: str | Path,
    keyframes_eval: str | Path,
    rollout_file: str | Path,
    curves: Mapping[str, str | Path],
    figures_dir: str | Path,
    index_path: str | Path,
    media_dir: str | Path,
    videos_per_suite: int = 2,
    scale: int = 4,
    stamp: str = "",
) -> dict:
    """The ``report`` stage: read the run's metrics (flat JSON files, merged) and claims, the prepared and key-frame
    eval splits, the rollout file, loss tables (``{stage: file}``, tab-separated with ``step`` and ``loss`` columns:
    DVCLive's ``loss.tsv``) and key-frame figures; write ``media_dir`` (videos, the teaser GIF, curves) and then
    ``index_path``, each to a temporary name first. The page links its files by paths relative to its own folder."""
    import h5py

    from kw.data.prepared_split import PreparedDataset
    from kw.io import atomic_path, read_json
    from kw.keyframes.selection import read_keyframes
    from kw.visual.video import labelled_panels, write_gif, write_h264

    index_path, media_dir, figures_dir = Path(index_path), Path(media_dir), Path(figures_dir)
    media = os.path.relpath(media_dir, index_path.parent)  # what the page's links start with
    metrics = {k: v for path in metrics_paths for k, v in read_json(path).items()}
    claims = read_json(claims_path) if claims_path else {}
    true_keyframes = read_keyframes(keyframes_eval).indices
    clips: List[Clip] = []
    labels = ["ground truth", "KeyWorld", "oracle key frames"]
    with atomic_path(media_dir, is_dir=True) as tmp:
        tables = {name: pd.read_csv(path, sep="\t") for name, path in curves.items()}
        training_curves(tables, tmp / "training_curves.png")
        with h5py.File(rollout_file, "r") as ro, PreparedDataset(prepared_eval) as ds:
            episodes = [int(e) for e in ro["episode"][()]]
            suite_of, instructions, frame_count = ds.column("suite"), ds.column("instruction"), ds.num_frames
            picked = episodes_per_suite([suite_of[e] for e in episodes], videos_per_suite)
            for suite, rows in picked.items():
                for n, i in enumerate(rows):
                    e = episodes[i]
                    videos = [ds.frames(e), ro["keyworld"][i], ro["oracle"][i]]
                    panels = labelled_panels(videos, labels, scale=scale, keyframes=_ticks(ro, i, true_keyframes[e]))
                    name = f"{suite}_{n}.mp4"
                    write_h264(tmp / name, panels, ds.fps)
                    clips.append(Clip(f"{media}/{name}", suite, e, instructions[e], start_s=len(panels) / 2 / ds.fps))
            teaser = next((rows[0] for s, rows in picked.items() if is_heldin(s) and rows), None)
            teaser = teaser if teaser is not None else next((rows[0] for rows in picked.values() if rows), None)
            if teaser is not None:
                e = episodes[teaser]
                videos = [ds.frames(e), ro["keyworld"][teaser], ro["oracle"][teaser]]
                write_gif(
                    tmp / TEASER,
                    labelled_panels(videos, labels, scale=2, keyframes=_ticks(ro, teaser, true_keyframes[e])),
                    ds.fps,
                )
    figures = [os.path.relpath(p, index_path.parent) for p in sorted(figures_dir.glob("*.png"))]
    k, count = metrics.get("keyframes"), metrics.get("episodes")
    details = [
        (
            "Quality per suite and method (PSNR dB and SSIM over frames 1-80; accuracies by the judge)",
            quality_table(metrics),
        ),
        (
            "Where quality is lost (generated key frames, first frame, gap RMSE, the judge on true videos)",
            diagnostics_table(metrics),
        ),
    ]
    notes = [
        "Methods: KeyWorld (the world model); the VAE ceiling (true key frames through the VAE, then gaps + "
        "FILM); oracle key frames (true key frames, learned gaps, FILM); retrieval and task mean (no generator: "
        "what memorising the training set scores); static (the first frame repeated: the floor a world model "
        "must beat)."
    ]
    stamp = f"K = {k} key frames of {frame_count}; {count} held-out episodes; {stamp}"
    paper = os.path.relpath(index_path.parent / "paper" / "index.html", index_path.parent)
    page = render(
        "keyworld: what this run shows",
        stamp,
        conclusion(metrics, claims),
        comparison_table(metrics),
        clips,
        timing_table(metrics),
        f"{media}/training_curves.png",
        details,
        figures,
        notes,
        links=[("the paper's tables (make paper)", paper)],
    )
    with atomic_path(index_path) as tmp:
        Path(tmp).write_text(page)
    return {"videos": len(clips), "figures": len(figures), "teaser": teaser is not None}
