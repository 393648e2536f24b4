"""The report a person opens in a browser: ``reports/index.html`` for one run (the ``report`` stage).

The page holds, in order: the quality table per suite with the reference rows (``kw.evaluation.evaluate``'s
rows: keyworld, vae, oracle, retrieval, task_mean, static; the held-out suites first, then the seen-task suite), where the generator loses quality (key frames, first frame, gap RMSE, the
judge's accuracy on true videos), inference time per episode by component, the training curves of the four training
stages, side-by-side videos (ground truth | KeyWorld | oracle key frames, labelled, KeyWorld's key frames marked on
a timeline under them) for a few episodes of each suite, and the key-frame figures.

Files, relative to the page's folder (``reports/``): ``index.html``; ``site/<suite>_<n>.mp4`` (H.264 yuv420p, what
browsers play, ``kw.report.video``) and ``site/training_curves.png``, written by this module; the key-frame figures
are linked where the ``keyframes`` stage wrote them (``keyframes/*.png``), not copied. Nothing on the page is
fetched from the network. Videos and frames: ``(F, H, W, 3) uint8`` RGB, upright.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Mapping, Sequence

import numpy as np
import pandas as pd

from kw.data.prepared_split import is_heldin
from kw.evaluation.evaluate import ROWS, per_suite

QUALITY = ("psnr", "ssim", "object_accuracy", "placement_accuracy")
DIAGNOSTICS = ("keyworld/keyframe_psnr", "keyworld/keyframe_ssim", "keyworld/first_frame_psnr", "gap_rmse",
               "judge_gt_correct")
COMPONENTS = ("generate", "gap", "interpolate", "total")
ALL = "held-out suites"  # the overall means: the paper's four suites, not the seen-task one
STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}
th{background:#f3f3f3}figure{display:inline-block;margin:0 1em 1em 0;vertical-align:top}
figcaption{font-size:0.85em;max-width:420px}img.figure{max-width:100%}"""


def suites(metrics: Mapping[str, float]) -> List[str]:
    """The suites the flat metrics cover (``<row>/<suite>/<metric>`` keys): the held-out ones sorted, then the
    seen-task suite (``<suite>_heldin``), which the overall means leave out."""
    return sorted(per_suite(dict(metrics)), key=lambda s: (is_heldin(s), s))


def _key(row: str, suite: str, metric: str) -> str:
    """The flat key of ``row``'s ``metric`` in ``suite`` (``ALL``: overall); ``row`` may be empty."""
    parts = [p for p in (row, None if suite == ALL else suite, metric) if p]
    return "/".join(parts)


def quality_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """PSNR (dB), SSIM, object and placement accuracy: one row per (suite, method), overall first; NaN where a
    metric is not available (no object tracks: real LIBERO)."""
    index, rows = [], []
    for suite in [ALL, *suites(metrics)]:
        for row in ROWS:
            index.append((suite, row))
            rows.append([metrics.get(_key(row, suite, m), np.nan) for m in QUALITY])
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["suite", "method"]), columns=QUALITY)


def diagnostics_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """Where quality is lost, per suite (overall first): generated key frames against the true ones, the first
    generated frame against the conditioning frame, the gap estimator's RMSE (frames), the judge on true videos."""
    data = {}
    for name in DIAGNOSTICS:
        row, _, metric = name.rpartition("/")
        data[name] = [metrics.get(_key(row, s, metric), np.nan) for s in [ALL, *suites(metrics)]]
    return pd.DataFrame(data, index=pd.Index([ALL, *suites(metrics)], name="suite"))


def timing_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """Seconds per episode by component (warm-up excluded), per suite and overall, and the share of gaps +
    interpolation in the total."""
    table = pd.DataFrame({f"{c} (s)": [metrics.get(_key("", s, f"time_{c}"), np.nan) for s in [ALL, *suites(metrics)]]
                          for c in COMPONENTS}, index=pd.Index([ALL, *suites(metrics)], name="suite"))
    table["gap + interpolation share"] = (table["gap (s)"] + table["interpolate (s)"]) / table["total (s)"]
    return table


def episodes_per_suite(suite_of: Sequence[str], count: int) -> Dict[str, List[int]]:
    """The first ``count`` positions of each suite in ``suite_of`` (one suite name per episode), suites sorted."""
    out: Dict[str, List[int]] = {}
    for i, s in enumerate(suite_of):
        picked = out.setdefault(s, [])
        if len(picked) < count:
            picked.append(i)
    return dict(sorted(out.items()))


def training_curves(curves: Mapping[str, pd.DataFrame], path: str | Path) -> None:
    """One panel per training stage: loss (log scale) against step, from each stage's ``step``/``loss`` table."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, max(len(curves), 1), figsize=(3.2 * max(len(curves), 1), 2.6), squeeze=False)
    for ax, (name, table) in zip(axes[0], curves.items()):
        if len(table):
            ax.plot(table["step"], table["loss"], lw=1)
            if (table["loss"] > 0).all():
                ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("loss", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})  # no version stamp: same data, same bytes
    plt.close(fig)


@dataclass(frozen=True)
class Clip:
    """One side-by-side video on the page: its file (relative to the page) and what it shows."""

    src: str
    suite: str
    episode: int
    instruction: str


def _table_html(table: pd.DataFrame, digits: int = 3) -> str:
    return table.to_html(float_format=lambda x: f"{x:.{digits}f}", na_rep="n/a", border=0)


def render(title: str, stamp: str, sections: Sequence[tuple], curves: str | None, clips: Sequence[Clip],
           figures: Sequence[str], notes: Sequence[str] = (),
           clips_heading: str = "Rollouts: ground truth | KeyWorld | oracle key frames",
           figures_heading: str = "Key-frame figures") -> str:
    """The page's HTML. ``sections``: ``(heading, DataFrame)`` tables; ``curves``: the training-curve image;
    ``clips``: the videos, grouped by suite in the given order; ``figures``: image paths (relative to the page)."""
    e = html.escape
    out = ["<!doctype html>", '<html lang="en"><head><meta charset="utf-8">', f"<title>{e(title)}</title>",
           f"<style>{STYLE}</style></head><body>", f"<h1>{e(title)}</h1>", f"<p>{e(stamp)}</p>"]
    out += [f"<p>{e(n)}</p>" for n in notes]
    for heading, table in sections:
        out += [f"<h2>{e(heading)}</h2>", _table_html(table)]
    if curves:
        out += ["<h2>Training curves</h2>", f'<img class="figure" src="{e(curves)}" alt="training curves">']
    if clips:
        out += [f"<h2>{e(clips_heading)}</h2>",
                "<p>KeyWorld's key frames are the ticks on the timeline under each video; the cursor is the "
                "current frame.</p>"]
        for suite in dict.fromkeys(c.suite for c in clips):
            out.append(f"<h3>{e(suite)}</h3>")
            for c in (c for c in clips if c.suite == suite):
                out += [f'<figure><video src="{e(c.src)}" controls muted loop playsinline preload="auto"></video>',
                        f"<figcaption>episode {c.episode}: {e(c.instruction)}</figcaption></figure>"]
    if figures:
        out.append(f"<h2>{e(figures_heading)}</h2>")
        out += [f'<figure><img class="figure" src="{e(f)}" alt="{e(Path(f).stem)}">'
                f"<figcaption>{e(Path(f).stem)}</figcaption></figure>" for f in figures]
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_index(metrics_paths: Sequence[str | Path], prepared_eval: str | Path, rollout_file: str | Path,
                curves: Mapping[str, str | Path], figures_dir: str | Path, index_path: str | Path,
                media_dir: str | Path, videos_per_suite: int = 2, scale: int = 2, stamp: str = "") -> dict:
    """The ``report`` stage: read the run's metrics (flat JSON files, merged), rollout file, loss tables (``{stage: file}``,
    tab-separated with ``step`` and ``loss`` columns: DVCLive's ``loss.tsv``) and
    key-frame figures; write ``media_dir`` (videos, curves) and then ``index_path``, each to a temporary name
    first. The page links its files by paths relative to its own folder."""
    import h5py

    from kw.data.prepared_split import PreparedDataset
    from kw.io import atomic_path, read_json
    from kw.report.video import labelled_panels, write_h264

    index_path, media_dir, figures_dir = Path(index_path), Path(media_dir), Path(figures_dir)
    media = os.path.relpath(media_dir, index_path.parent)  # what the page's links start with
    metrics = {k: v for path in metrics_paths for k, v in read_json(path).items()}
    clips: List[Clip] = []
    with atomic_path(media_dir, is_dir=True) as tmp:
        tables = {name: pd.read_csv(path, sep="\t") for name, path in curves.items()}
        training_curves(tables, tmp / "training_curves.png")
        with h5py.File(rollout_file, "r") as ro, PreparedDataset(prepared_eval) as ds:
            episodes = [int(e) for e in ro["episode"][()]]
            suite_of, instructions = ds.column("suite"), ds.column("instruction")
            for suite, rows in episodes_per_suite([suite_of[e] for e in episodes], videos_per_suite).items():
                for n, i in enumerate(rows):
                    e = episodes[i]
                    positions = np.concatenate([[0], np.cumsum(ro["gaps"][i])])
                    panels = labelled_panels([ds.frames(e), ro["keyworld"][i], ro["oracle"][i]],
                                             ["ground truth", "KeyWorld", "oracle key frames"], scale=scale,
                                             keyframes=positions)
                    name = f"{suite}_{n}.mp4"
                    write_h264(tmp / name, panels, ds.fps)
                    clips.append(Clip(f"{media}/{name}", suite, e, instructions[e]))
    figures = [os.path.relpath(p, index_path.parent) for p in sorted(figures_dir.glob("*.png"))]
    k, count = metrics.get("keyframes"), metrics.get("episodes")
    sections = [("Quality per held-out suite (PSNR dB and SSIM over frames 1-80; accuracies by the judge)",
                 quality_table(metrics)),
                ("Where quality is lost", diagnostics_table(metrics)),
                ("Inference time per episode", timing_table(metrics))]
    notes = ["Rows: keyworld (the world model), vae (true key frames through the VAE, then gaps + FILM: the ceiling "
             "of anything decoded by the VAE), oracle (true key frames + learned gaps + FILM), static (the first "
             "frame repeated: the floor a world model must beat)."]
    page = render(f"keyworld: K = {k}, {count} held-out episodes", stamp, sections,
                  f"{media}/training_curves.png", clips, figures, notes)
    with atomic_path(index_path) as tmp:
        Path(tmp).write_text(page)
    return {"videos": len(clips), "figures": len(figures)}
