"""The paper's experiments as ``dvc exp run`` variants of the one pipeline, and the report of their tables.

Variants (paper section 4): KeyWorld-10/20/40 (RDP key frames at 10/20/40%), Uniform-20 (the ablation) and
frame-to-frame (``keyframe_ratio=1.0``). :func:`run_variants` runs each with ``dvc exp run -n <name> -S ...`` (DVC
reruns only what a variant invalidates), keeps its metrics and per-episode table under
``reports/paper/runs/<name>/`` and leaves the workspace on its own (default) variant afterwards; :func:`write_report` turns those into ``reports/paper/README.md`` with PNG figures:

- Table 1: inference time per episode by component, and the speed-up over frame-to-frame;
- Table 2: quality (PSNR, SSIM, object-level accuracy) per suite, frame-to-frame vs KeyWorld-20, with the static and
  oracle reference rows and the judge's accuracy on true videos;
- Table 3: KeyWorld-20 vs Uniform-20 per suite;
- Figure 4: cost bars and the CV-weighted normalised quality index of every density, with its raw data: each
  (metric, suite) column is min-max normalised across the variants to [0, 1] and weighted by its coefficient of
  variation across them (std / mean; constant columns get weight 0), the index is the weighted mean;
- Appendix E: gap RMSE (frames) of the gap estimator on true key frames, per variant and suite;
- Figure 3: per-episode PSNR/SSIM gain of KeyWorld-20 over Uniform-20 against trajectory complexity (cumulative
  absolute change of the z-scored robot state), with a least-squares line;
- frame strips (ground truth, KeyWorld-20, Uniform-20, frame-to-frame) for a few episodes.
Each table says which profile and machine produced it.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np
import pandas as pd

from kw.data.prepared_split import is_heldin


@dataclass(frozen=True)
class Variant:
    name: str
    overrides: Sequence[str]


VARIANTS = (
    Variant("keyworld-20", ("keyframe_ratio=0.2", "keyframes.selection=rdp")),
    Variant("keyworld-10", ("keyframe_ratio=0.1", "keyframes.selection=rdp")),
    Variant("keyworld-40", ("keyframe_ratio=0.4", "keyframes.selection=rdp")),
    Variant("uniform-20", ("keyframe_ratio=0.2", "keyframes.selection=uniform")),
    Variant("frame-to-frame", ("keyframe_ratio=1.0", "keyframes.selection=rdp")),
)
QUALITY = ("psnr", "ssim", "object_accuracy")
RUNS = Path("reports/paper/runs")
STRIPS = 3  # episodes shown as frame strips (the first of the rollout)
VIDEOS_PER_SUITE = 1  # episodes per suite kept as videos for index.html
PAGE_VARIANTS = ("keyworld-20", "frame-to-frame", "uniform-20")  # the videos' panels after the ground truth


def run_variants(repo: str | Path, variants: Sequence[Variant] = VARIANTS, extra: Sequence[str] = (),
                 dvc: str = "dvc") -> None:
    """``dvc exp run`` each variant in turn; keep its metrics, episode table and rollout videos. The workspace is
    left as it was found: its params, lock, metrics and plots are put back and ``dvc checkout`` restores the
    outputs they name (from DVC's cache, where the experiments left them)."""
    repo = Path(repo)
    saved = workspace_files(repo)
    try:
        for v in variants:
            run_variant(repo, v, extra, dvc)
        (repo / RUNS / "machine.json").write_text(json.dumps(machine(repo), indent=2))
    finally:
        for rel, data in saved.items():
            (repo / rel).write_bytes(data)
        print("$ dvc checkout  (back to the workspace's own params and outputs)", flush=True)
        restored = subprocess.run([dvc, "checkout", "--quiet"], cwd=repo, capture_output=True, text=True)
        if restored.returncode:  # said, not raised: an exception here would hide the variant's own failure
            print(f"make paper: `dvc checkout` failed ({restored.returncode}); the workspace's outputs are not back on "
                  f"its params: {' '.join(restored.stderr.split())[:300]}", file=sys.stderr, flush=True)


def workspace_files(repo: Path) -> Dict[str, bytes]:
    """What ``dvc exp run`` rewrites in place and DVC's cache does not keep: params, lock, metrics and the training
    stages' DVCLive folders (their metrics and curves)."""
    rels = ["params.yaml", "dvc.lock"] + [str(p.relative_to(repo)) for folder in ("metrics", "dvclive")
                                          for p in sorted((repo / folder).rglob("*")) if p.is_file()]
    return {rel: (repo / rel).read_bytes() for rel in rels if (repo / rel).is_file()}


def run_variant(repo: Path, v: Variant, extra: Sequence[str] = (), dvc: str = "dvc") -> None:
    """One ``dvc exp run``; its metrics, episode table and three rollout videos go to ``reports/paper/runs/<name>``."""
    import h5py

    subprocess.run([dvc, "exp", "remove", v.name], cwd=repo, capture_output=True)  # a rerun replaces it
    args = [dvc, "exp", "run", "-n", v.name]
    for o in (*v.overrides, *extra):
        args += ["-S", o]
    print("$", " ".join(args), flush=True)
    subprocess.run(args, cwd=repo, check=True)
    out = repo / RUNS / v.name
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy2(repo / "metrics" / "eval.json", out / "eval.json")
    shutil.copy2(repo / "metrics" / "timing.json", out / "timing.json")
    shutil.copy2(repo / "reports" / "evaluate" / "episodes.csv", out / "episodes.csv")
    from kw.data.prepared_split import PreparedDataset
    from kw.report.site import episodes_per_suite

    with h5py.File(repo / "data" / "rollout" / "rollout.h5", "r") as f:  # videos for the strips and the page
        episodes = f["episode"][()]
        with PreparedDataset(repo / "data" / "prepared" / "eval.h5") as ds:
            suite_of = ds.column("suite")
        per_suite = episodes_per_suite([suite_of[int(e)] for e in episodes], VIDEOS_PER_SUITE)
        keep = sorted(set(range(min(STRIPS, len(episodes)))) | {i for rows in per_suite.values() for i in rows})
        np.savez_compressed(out / "videos.npz", keyworld=f["keyworld"][keep], oracle=f["oracle"][keep],
                            gaps=f["gaps"][keep], episode=episodes[keep])


def machine(repo: str | Path = ".") -> dict:
    import yaml

    params = yaml.safe_load((Path(repo) / "params.yaml").read_text())
    try:
        import torch

        device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "CPU"
    except Exception:  # pragma: no cover - torch is a dependency
        device = "CPU"
    return {"profile": params.get("profile"), "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}, "
            f"{os.cpu_count()} cores", "device": device, "python": platform.python_version()}


def load_runs(runs: Path) -> Dict[str, dict]:
    return {p.name: {"metrics": {**json.loads((p / "eval.json").read_text()), **(  # times: their own file
                        json.loads((p / "timing.json").read_text()) if (p / "timing.json").is_file() else {})},
                     "episodes": pd.read_csv(p / "episodes.csv")}
            for p in sorted(runs.iterdir()) if (p / "eval.json").is_file()}


def suites_of(metrics: dict) -> List[str]:
    """The paper's held-out suites in a run's metrics (a seen-task suite, ``<suite>_heldin``, is not the paper's)."""
    return sorted({k.split("/")[1] for k in metrics if k.startswith("keyworld/") and k.count("/") == 2
                   and not is_heldin(k.split("/")[1])})


def quality_index(table: pd.DataFrame) -> pd.Series:
    """``table``: rows = variants, columns = (metric, suite) values. Min-max normalise each column to [0, 1]
    across the variants, weight it by its coefficient of variation, average: one index per variant."""
    lo, hi = table.min(), table.max()
    span = (hi - lo).replace(0, np.nan)
    normed = ((table - lo) / span).fillna(0.0)
    mean = table.mean().replace(0, np.nan)
    cv = (table.std(ddof=0) / mean.abs()).fillna(0.0)
    if cv.sum() == 0:
        return pd.Series(0.0, index=table.index)
    return (normed * cv).sum(axis=1) / cv.sum()


def _fmt(x, digits=3) -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.{digits}f}"


def _md(df: pd.DataFrame, digits=3) -> str:
    cols = list(df.columns)
    lines = ["| | " + " | ".join(str(c) for c in cols) + " |", "|---|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        lines.append(f"| {idx} | " + " | ".join(_fmt(row[c], digits) if not isinstance(row[c], str) else row[c]
                                             for c in cols) + " |")
    return "\n".join(lines)


def tables(runs: Dict[str, dict]) -> Dict[str, pd.DataFrame]:
    """Every table of the report as DataFrames (missing variants are left out)."""
    out: Dict[str, pd.DataFrame] = {}
    m = {name: r["metrics"] for name, r in runs.items()}
    any_metrics = next(iter(m.values()))
    suites = suites_of(any_metrics)
    timing = pd.DataFrame({name: {"key frames (s)": mm.get("time_generate"), "gaps (s)": mm.get("time_gap"),
                                  "interpolation (s)": mm.get("time_interpolate"), "total (s)": mm.get("time_total")}
                           for name, mm in m.items()}).T
    if "frame-to-frame" in m:
        timing["speed-up vs frame-to-frame"] = m["frame-to-frame"]["time_total"] / timing["total (s)"]
    timing["gaps + interpolation share"] = (timing["gaps (s)"] + timing["interpolation (s)"]) / timing["total (s)"]
    out["table1_time"] = timing
    ref = m.get("keyworld-20") or any_metrics

    def row(metrics: dict, prefix: str) -> dict:
        cells = {f"{s} {q}": metrics.get(f"{prefix}/{s}/{q}") for s in suites for q in QUALITY}
        cells.update({f"all {q}": metrics.get(f"{prefix}/{q}") for q in QUALITY})
        return cells

    for title, names in (("table2_quality", ["frame-to-frame", "keyworld-20"]),
                         ("table3_rdp_vs_uniform", ["uniform-20", "keyworld-20"])):
        data = {name: row(m[name], "keyworld") for name in names if name in m}
        data.update({f"{r} (reference)": row(ref, r) for r in ("static", "retrieval", "vae", "oracle")})
        out[title] = pd.DataFrame(data).T
    density = [n for n in ("keyworld-10", "keyworld-20", "keyworld-40", "frame-to-frame") if n in m]
    if density:
        raw = pd.DataFrame({n: {f"{q} {s}": m[n].get(f"keyworld/{s}/{q}") for q in QUALITY for s in suites}
                            for n in density}).T.astype(float)
        raw = raw.dropna(axis=1, how="all").fillna(0.0)
        fig4 = pd.DataFrame({"total time (s)": [m[n]["time_total"] for n in density],
                             "quality index": quality_index(raw).values}, index=density)
        for s in suites:  # the paper's Figure 4 has one panel per test set: the index over that suite's columns
            cols = [c for c in raw.columns if c.endswith(f" {s}")]
            if cols:
                fig4[f"quality index {s}"] = quality_index(raw[cols]).values
        out["figure4_density"] = fig4
        out["figure4_raw"] = raw
    out["appendixE_gap_rmse"] = pd.DataFrame(
        {n: {s: mm.get(f"{s}/gap_rmse") for s in suites + ["all"]} for n, mm in m.items()}).T
    out["appendixE_gap_rmse"]["all"] = [mm.get("gap_rmse") for mm in m.values()]
    claims = claims_table(runs)
    if not claims.empty:
        out["claims_intervals"] = claims
    return out


PAPER_CLAIMS = (("keyworld-20", "frame-to-frame"), ("keyworld-20", "uniform-20"), ("keyworld-20", "static"),
                ("keyworld-20", "retrieval"))


def claims_table(runs: Dict[str, dict]) -> pd.DataFrame:
    """The report's comparisons with paired bootstrap 95% intervals over episodes (:mod:`kw.evaluation.intervals`):
    KeyWorld-20 against frame-to-frame and Uniform-20 (its keyworld row in each run, paired by episode) and against
    the static and retrieval rows of its own run; over the held-out suites, per held-out suite, and on the seen-task
    suite where there is one. Empty without a keyworld-20 run."""
    from kw.evaluation.intervals import METRICS, compare_rows

    if "keyworld-20" not in runs:
        return pd.DataFrame()
    base = runs["keyworld-20"]["episodes"]
    table = base[["episode", "suite"]].copy()
    for row in ("static", "retrieval"):
        for metric in METRICS:
            if f"{row}/{metric}" in base:
                table[f"{row}/{metric}"] = base[f"{row}/{metric}"].values
    for name, run in runs.items():
        cols = {f"keyworld/{m}": f"{name}/{m}" for m in METRICS if f"keyworld/{m}" in run["episodes"]}
        other = run["episodes"][["episode", *cols]].rename(columns=cols)
        table = table.merge(other, on="episode", how="left")
    groups = {"held-out suites": ~table["suite"].map(is_heldin)}
    groups.update({suite: table["suite"] == suite for suite in sorted(table["suite"].unique())})
    claims = compare_rows(table, [p for p in PAPER_CLAIMS if f"{p[1]}/psnr" in table], groups)
    if claims.empty:
        return claims
    from kw.evaluation.intervals import Comparison

    text = [Comparison(c.difference, c.low, c.high, c.episodes).describe(2 if c.metric == "psnr" else 3)
            for c in claims.itertuples()]
    return pd.DataFrame({"difference [95% interval]": text, "episodes": claims["episodes"].astype(float).values},
                        index=[f"{c.group}: {c.a} - {c.b}, {c.metric}" for c in claims.itertuples()])


PAPER_SCALE = Path("benchmarks/results/paper_scale.csv")


def counted_table1(repo: Path) -> pd.DataFrame | None:
    """Table 1 at paper shape as ``benchmarks/paper_scale.py`` counted it (FLOPs, not seconds), or None when the
    repository holds no count."""
    path = Path(repo) / PAPER_SCALE
    if not path.is_file():
        return None
    counted = pd.read_csv(path).set_index("variant")
    return counted[["K", "generate TFLOP", "gap TFLOP", "interpolate TFLOP", "total TFLOP", "speed-up",
                    "paper speed-up", "gaps+interp share"]].rename(
        columns={"speed-up": "speed-up (counted)", "paper speed-up": "speed-up (paper, timed)"})


def _compare(a: dict, b: dict, metric: str, suites: Sequence[str]) -> str:
    """"0.712 vs 0.698: higher (3 of 4 suites)" for ``<row>/<metric>`` of the keyworld row of two runs."""
    x, y = a.get(f"keyworld/{metric}"), b.get(f"keyworld/{metric}")
    if x is None or y is None:
        return "not measured"
    word = "higher" if x > y else "lower" if x < y else "equal"
    wins = sum(a.get(f"keyworld/{s}/{metric}", np.nan) > b.get(f"keyworld/{s}/{metric}", np.nan) for s in suites)
    return f"{x:.3f} vs {y:.3f}: {word} (higher in {wins} of {len(suites)} suites)"


def verdicts(metrics: Dict[str, dict]) -> List[str]:
    """The paper's claims checked on these runs, in words, whichever way the numbers fall: KeyWorld-20 against
    frame-to-frame (quality and speed) and RDP against Uniform. ``metrics``: ``{variant: eval.json}``."""
    out: List[str] = []
    suites = suites_of(next(iter(metrics.values())))
    kw20, f2f, uni = (metrics.get(n) for n in ("keyworld-20", "frame-to-frame", "uniform-20"))
    if kw20 and f2f:
        ratio = f2f["time_total"] / kw20["time_total"]
        out.append(f"KeyWorld-20 against frame-to-frame: SSIM {_compare(kw20, f2f, 'ssim', suites)}; object "
                   f"accuracy {_compare(kw20, f2f, 'object_accuracy', suites)}; PSNR "
                   f"{_compare(kw20, f2f, 'psnr', suites)}. End to end it is {ratio:.2f}x "
                   f"{'faster' if ratio >= 1 else 'slower'} ({kw20['time_total']:.3f} s vs "
                   f"{f2f['time_total']:.3f} s per episode).")
    if kw20 and uni:
        out.append(f"RDP (KeyWorld-20) against Uniform-20: PSNR {_compare(kw20, uni, 'psnr', suites)}; SSIM "
                   f"{_compare(kw20, uni, 'ssim', suites)}; object accuracy "
                   f"{_compare(kw20, uni, 'object_accuracy', suites)}.")
    if kw20 and "static/psnr" in kw20:
        out.append(f"KeyWorld-20 against the first frame repeated (static): PSNR {kw20['keyworld/psnr']:.2f} vs "
                   f"{kw20['static/psnr']:.2f} dB, SSIM {kw20['keyworld/ssim']:.3f} vs {kw20['static/ssim']:.3f}.")
    return out


def complexity_gain(runs: Dict[str, dict], metric: str = "psnr") -> pd.DataFrame:
    """Per episode: trajectory complexity and the gain of KeyWorld-20 over Uniform-20 in ``metric``."""
    a, b = runs["keyworld-20"]["episodes"], runs["uniform-20"]["episodes"]
    merged = a[["episode", "suite", "state_change", f"keyworld/{metric}"]].merge(
        b[["episode", f"keyworld/{metric}"]], on="episode", suffixes=("_rdp", "_uniform"))
    merged["gain"] = merged[f"keyworld/{metric}_rdp"] - merged[f"keyworld/{metric}_uniform"]
    return merged


def write_report(repo: str | Path = ".", out_dir: str | Path = "reports/paper") -> Path:
    """Markdown + PNGs from ``reports/paper/runs``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    repo, out_dir = Path(repo), Path(repo) / out_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = load_runs(repo / RUNS)
    if not runs:
        raise FileNotFoundError(f"{repo / RUNS}: no runs (make paper runs them first)")
    info = json.loads((repo / RUNS / "machine.json").read_text()) if (repo / RUNS / "machine.json").is_file() \
        else machine(repo)
    where = f"profile `{info['profile']}`, {info['machine']}, device {info['device']}"
    t = tables(runs)
    counted = counted_table1(repo)
    if counted is not None:
        t["table1_counted"] = counted
    lines = ["# KeyWorld: the paper's tables, reproduced", "", f"Produced by: {where}. Variants: "
             + ", ".join(runs) + ".", ""]
    claims = verdicts({name: r["metrics"] for name, r in runs.items()})
    if claims:
        lines += ["## The paper's claims at this scale", ""] + [f"- {c}" for c in claims] + [""]
    captions = {"table1_time": "Table 1: inference time per episode by component (warm-up excluded)",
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
                                    "(\"not significant\" where the interval holds 0)"}
    for key, df in t.items():
        stamp = [] if key == "table1_counted" else [f"_{where}_", ""]  # counted, not run on this machine
        lines += [f"## {captions[key]}", "", *stamp, _md(df), ""]
    judge = next(iter(runs.values()))["metrics"].get("judge_gt_correct")
    if judge is not None:
        lines += [f"Judge accuracy on ground-truth videos: {judge:.3f} (the object-level accuracy above is read "
                  "by this judge).", ""]
    if "figure4_density" in t:
        d = t["figure4_density"]
        panels = [c for c in d.columns if c.startswith("quality index ")] or ["quality index"]
        fig, axes = plt.subplots(1, len(panels), figsize=(3.4 * len(panels), 3.2), squeeze=False)
        ticks = [n.replace("keyworld-", "").replace("frame-to-frame", "f2f") + ("%" if n.startswith("keyworld") else "")
                 for n in d.index]  # key-frame share of the 81 frames
        for ax, col in zip(axes[0], panels):
            ax.bar(ticks, d["total time (s)"], color="#9db4d6")
            ax.set_ylabel("time per episode (s)", fontsize=8)
            ax.tick_params(labelsize=7)
            twin = ax.twinx()
            twin.plot(ticks, d[col], "o-", color="#c0392b")
            twin.set_ylim(-0.05, 1.05)
            twin.tick_params(labelsize=7)
            ax.set_title(col.replace("quality index ", "") if col != "quality index" else "all suites", fontsize=9)
        fig.suptitle(f"cost (bars) and quality index (line) per density, one panel per test set ({info['profile']})",
                     fontsize=9)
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
            lines += [f"## Figure 3 ({metric}): gain against trajectory complexity", "",
                      f"Least-squares trend: gain = {slope:.4g} x complexity + {intercept:.4g} "
                      f"({len(g)} episodes; data in `figure3_{metric}.csv`).", "",
                      f"![Figure 3 {metric}](figure3_{metric}.png)", ""]
    strips = _frame_strips(repo, runs, out_dir)
    if strips:
        lines += ["## Frame strips (rows: ground truth, then each variant, named on the left; every 10th frame, "
                  "numbered 0-80)", ""]
        lines += [f"![{p.stem}]({p.name})" for p in strips] + [""]
    (out_dir / "README.md").write_text("\n".join(lines) + "\n")
    write_page(repo, out_dir, runs, t, captions, claims, where)
    return out_dir / "README.md"


def write_page(repo: Path, out_dir: Path, runs: Dict[str, dict], t: Dict[str, pd.DataFrame],
               captions: Dict[str, str], claims: Sequence[str], where: str) -> Path:
    """``out_dir/index.html``: the report's tables, claims and figures, and for the episodes every variant kept,
    videos of ground truth | KeyWorld-20 | oracle key frames | frame-to-frame | Uniform-20 (``out_dir/videos/``),
    KeyWorld-20's key frames marked on the timeline."""
    from kw.data.prepared_split import PreparedDataset
    from kw.io import atomic_path
    from kw.report.site import Clip, render
    from kw.visual.video import labelled_panels, write_h264

    names = [n for n in PAGE_VARIANTS if (repo / RUNS / n / "videos.npz").is_file()]
    clips: List[Clip] = []
    labels = ["ground truth"]
    if names and (repo / "data" / "prepared" / "eval.h5").is_file():
        videos = {n: dict(np.load(repo / RUNS / n / "videos.npz")) for n in names}
        first = videos[names[0]]
        labels += names[:1] + (["oracle key frames"] if "oracle" in first else []) + names[1:]
        shared = [int(e) for e in first["episode"] if all(int(e) in v["episode"] for v in videos.values())]
        with atomic_path(out_dir / "videos", is_dir=True) as tmp, \
                PreparedDataset(repo / "data" / "prepared" / "eval.h5") as ds:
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
                name = f"episode_{e}.mp4"
                write_h264(tmp / name, labelled_panels(panels, labels, keyframes=marks), ds.fps)
                clips.append(Clip(f"videos/{name}", suite_of[e], e, instructions[e]))
    clips.sort(key=lambda c: (c.suite, c.episode))
    figures = [p.name for p in sorted(out_dir.glob("*.png"))]
    page = render("KeyWorld: the paper's tables, reproduced", f"Produced by: {where}.",
                  [(captions[k], df) for k, df in t.items()], None, clips, figures, notes=claims,
                  clips_heading="Rollouts: " + " | ".join(labels),
                  figures_heading="Figures and frame strips")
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

    order = [n for n in ("keyworld-20", "uniform-20", "frame-to-frame") if (repo / RUNS / n / "videos.npz").is_file()]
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
