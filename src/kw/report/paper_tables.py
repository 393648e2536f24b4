"""The paper's tables from the variants' results (:mod:`kw.report.paper_runs`): pure functions from the runs'
metrics and per-episode tables to DataFrames, and the claims in words.

- Table 1: inference time per episode by component, and the speed-up over frame-to-frame;
- Table 2: quality (PSNR, SSIM, object-level accuracy) per suite, frame-to-frame vs KeyWorld-20, with the static and
  oracle reference rows and the judge's accuracy on true videos;
- Table 3: KeyWorld-20 vs Uniform-20 per suite;
- Figure 4: cost and the CV-weighted normalised quality index of every density, with its raw data: each
  (metric, suite) column is min-max normalised across the variants to [0, 1] and weighted by its coefficient of
  variation across them (std / mean; constant columns get weight 0), the index is the weighted mean;
- Appendix E: gap RMSE (frames) of the gap estimator on true key frames, per variant and suite;
- Figure 3's data: per-episode PSNR/SSIM gain of KeyWorld-20 over Uniform-20 against trajectory complexity;
- the claims with paired bootstrap intervals, and Table 1 at paper shape as counted by ``benchmarks/paper_scale.py``.

``runs``: ``{variant name: {"metrics": flat metrics, "episodes": per-episode DataFrame, "timed_on": machine}}``.
Times are compared only between variants timed on one machine (:func:`timed_alike`): a speed-up, a Figure 4 bar
and the speed claim are left out for a variant timed elsewhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Sequence

import numpy as np
import pandas as pd

from kw.data.prepared_split import is_seen_goal

QUALITY = ("psnr", "ssim", "object_accuracy", "placement_accuracy")
TIME_REFERENCES = ("frame-to-frame", "keyworld-20")  # whose machine the times are compared on: the first present


def timed_alike(runs: Dict[str, dict]) -> Dict[str, bool]:
    """Per variant: were its times measured on the machine (``timed_on``) of the first of :data:`TIME_REFERENCES`
    present? Runs with no record count as one machine (collected before machines were recorded, by one session)."""
    reference = next((n for n in TIME_REFERENCES if n in runs), None)
    if reference is None:
        return {name: True for name in runs}
    return {name: run.get("timed_on") == runs[reference].get("timed_on") for name, run in runs.items()}


def timed_on_label(run: dict) -> str:
    return run.get("timed_on") or "not recorded"


def suites_of(metrics: dict) -> List[str]:
    """The paper's held-out suites in a run's metrics (a seen-task suite, ``<suite>_heldin``, is not the paper's)."""
    return sorted(
        {
            k.split("/")[1]
            for k in metrics
            if k.startswith("keyworld/") and k.count("/") == 2 and not is_seen_goal(k.split("/")[1])
        }
    )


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


def tables(runs: Dict[str, dict]) -> Dict[str, pd.DataFrame]:
    """Every table of the report as DataFrames (missing variants are left out)."""
    out: Dict[str, pd.DataFrame] = {}
    m = {name: r["metrics"] for name, r in runs.items()}
    any_metrics = next(iter(m.values()))
    suites = suites_of(any_metrics)
    timing = pd.DataFrame(
        {
            name: {
                "key frames (s)": mm.get("time_generate"),
                "gaps (s)": mm.get("time_gap"),
                "interpolation (s)": mm.get("time_interpolate"),
                "total (s)": mm.get("time_total"),
            }
            for name, mm in m.items()
        }
    ).T
    alike = pd.Series(timed_alike(runs))
    if "frame-to-frame" in m:
        speed_up = m["frame-to-frame"]["time_total"] / timing["total (s)"]
        timing["speed-up vs frame-to-frame"] = speed_up.where(alike.reindex(timing.index))
    timing["gaps + interpolation share"] = (timing["gaps (s)"] + timing["interpolation (s)"]) / timing["total (s)"]
    timing["timed on"] = [timed_on_label(runs[name]) for name in timing.index]
    out["table1_time"] = timing
    ref = m.get("keyworld-20") or any_metrics

    def row(metrics: dict, prefix: str) -> dict:
        cells = {f"{s} {q}": metrics.get(f"{prefix}/{s}/{q}") for s in suites for q in QUALITY}
        cells.update({f"all {q}": metrics.get(f"{prefix}/{q}") for q in QUALITY})
        return cells

    for title, names in (
        ("table2_quality", ["frame-to-frame", "keyworld-20"]),
        ("table3_rdp_vs_uniform", ["uniform-20", "keyworld-20"]),
    ):
        if title == "table3_rdp_vs_uniform" and "uniform-20" not in m:
            continue  # the ablation's table needs its row
        data = {name: row(m[name], "keyworld") for name in names if name in m}
        data.update({f"{r} (reference)": row(ref, r) for r in ("static", "retrieval", "vae", "oracle")})
        out[title] = pd.DataFrame(data).T
    density = [n for n in ("keyworld-10", "keyworld-20", "keyworld-40", "frame-to-frame") if n in m]
    if density:
        raw = pd.DataFrame(
            {n: {f"{q} {s}": m[n].get(f"keyworld/{s}/{q}") for q in QUALITY for s in suites} for n in density}
        ).T.astype(float)
        raw = raw.dropna(axis=1, how="all").fillna(0.0)
        fig4 = pd.DataFrame(
            {
                "total time (s)": [m[n]["time_total"] if alike[n] else np.nan for n in density],
                "quality index": quality_index(raw).values,
            },
            index=density,
        )
        for s in suites:  # the paper's Figure 4 has one panel per test set: the index over that suite's columns
            cols = [c for c in raw.columns if c.endswith(f" {s}")]
            if cols:
                fig4[f"quality index {s}"] = quality_index(raw[cols]).values
        out["figure4_density"] = fig4
        out["figure4_raw"] = raw
    out["appendixE_gap_rmse"] = pd.DataFrame(
        {n: {s: mm.get(f"{s}/gap_rmse") for s in suites + ["all"]} for n, mm in m.items()}
    ).T
    out["appendixE_gap_rmse"]["all"] = [mm.get("gap_rmse") for mm in m.values()]
    claims = claims_table(runs)
    if not claims.empty:
        out["claims_intervals"] = claims
    return out


PAPER_CLAIMS = (
    ("keyworld-20", "frame-to-frame"),
    ("keyworld-20", "uniform-20"),
    ("keyworld-20", "static"),
    ("keyworld-20", "retrieval"),
)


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
    groups = {"held-out suites": ~table["suite"].map(is_seen_goal)}
    groups.update({suite: table["suite"] == suite for suite in sorted(table["suite"].unique())})
    claims = compare_rows(table, [p for p in PAPER_CLAIMS if f"{p[1]}/psnr" in table], groups)
    if claims.empty:
        return claims
    from kw.evaluation.intervals import Comparison

    text = [
        Comparison(c.difference, c.low, c.high, c.episodes).describe(2 if c.metric == "psnr" else 3)
        for c in claims.itertuples()
    ]
    return pd.DataFrame(
        {"difference [95% interval]": text, "episodes": claims["episodes"].astype(int).values},
        index=[f"{c.group}: {c.a} - {c.b}, {c.metric}" for c in claims.itertuples()],
    )


PAPER_SCALE = Path("benchmarks/results/paper_scale.csv")


def counted_table1(repo: Path) -> pd.DataFrame | None:
    """Table 1 at paper shape as ``benchmarks/paper_scale.py`` counted it (FLOPs, not seconds), or None when the
    repository holds no count."""
    path = Path(repo) / PAPER_SCALE
    if not path.is_file():
        return None
    counted = pd.read_csv(path).set_index("variant")
    return counted[
        [
            "K",
            "generate TFLOP",
            "gap TFLOP",
            "interpolate TFLOP",
            "total TFLOP",
            "speed-up",
            "paper speed-up",
            "gaps+interp share",
        ]
    ].rename(columns={"speed-up": "speed-up (counted)", "paper speed-up": "speed-up (paper, timed)"})


def _compare(a: dict, b: dict, metric: str, suites: Sequence[str], interval: str | None = None) -> str:
    """ "0.712 vs 0.698: higher (3 of 4 suites)" for ``<row>/<metric>`` of the keyworld row of two runs; with the
    held-out paired ``interval`` (:func:`claims_table`'s text), "not different" where it holds 0."""
    x, y = a.get(f"keyworld/{metric}"), b.get(f"keyworld/{metric}")
    if x is None or y is None:
        return "not measured"
    word = "higher" if x > y else "lower" if x < y else "equal"
    if interval is not None and "not significant" in interval:
        word = "not different (the 95% interval holds 0)"
    wins = sum(a.get(f"keyworld/{s}/{metric}", np.nan) > b.get(f"keyworld/{s}/{metric}", np.nan) for s in suites)
    return f"{x:.3f} vs {y:.3f}: {word} (higher in {wins} of {len(suites)} suites)"


def verdicts(
    metrics: Dict[str, dict], same_machine: Dict[str, bool] | None = None, intervals: pd.DataFrame | None = None
) -> List[str]:
    """The paper's claims checked on these runs, in words, whichever way the numbers fall: KeyWorld-20 against
    frame-to-frame (quality and speed) and RDP against Uniform. ``metrics``: ``{variant: eval.json}``;
    ``same_machine``: :func:`timed_alike` (default: all timed on one machine); ``intervals``: :func:`claims_table`,
    whose held-out intervals decide "higher" or "not different"."""
    out: List[str] = []
    suites = suites_of(next(iter(metrics.values())))
    kw20, f2f, uni = (metrics.get(n) for n in ("keyworld-20", "frame-to-frame", "uniform-20"))

    def against(other: dict, name: str, metric: str) -> str:
        label = f"held-out suites: keyworld-20 - {name}, {metric}"
        text = None if intervals is None or label not in intervals.index else intervals.loc[label].iloc[0]
        return _compare(kw20, other, metric, suites, text)

    if kw20 and f2f:
        ratio = f2f["time_total"] / kw20["time_total"]
        speed = (
            f"End to end it is {ratio:.2f}x {'faster' if ratio >= 1 else 'slower'} "
            f"({kw20['time_total']:.3f} s vs {f2f['time_total']:.3f} s per episode)."
            if (same_machine or {}).get("keyworld-20", True)
            else "Their speeds are not compared: they were timed on different machines."
        )
        out.append(
            f"KeyWorld-20 against frame-to-frame: SSIM {against(f2f, 'frame-to-frame', 'ssim')}; object "
            f"accuracy {against(f2f, 'frame-to-frame', 'object_accuracy')}; placement "
            f"{against(f2f, 'frame-to-frame', 'placement_accuracy')}; PSNR "
            f"{against(f2f, 'frame-to-frame', 'psnr')}. {speed}"
        )
    if kw20 and uni:
        out.append(
            f"RDP (KeyWorld-20) against Uniform-20: PSNR {against(uni, 'uniform-20', 'psnr')}; SSIM "
            f"{against(uni, 'uniform-20', 'ssim')}; object accuracy "
            f"{against(uni, 'uniform-20', 'object_accuracy')}."
        )
    if kw20 and "static/psnr" in kw20:
        out.append(
            f"KeyWorld-20 against the first frame repeated (static): PSNR {kw20['keyworld/psnr']:.2f} vs "
            f"{kw20['static/psnr']:.2f} dB, SSIM {kw20['keyworld/ssim']:.3f} vs {kw20['static/ssim']:.3f}."
        )
    return out


def complexity_gain(runs: Dict[str, dict], metric: str = "psnr") -> pd.DataFrame:
    """Per episode: trajectory complexity and the gain of KeyWorld-20 over Uniform-20 in ``metric``."""
    a, b = runs["keyworld-20"]["episodes"], runs["uniform-20"]["episodes"]
    merged = a[["episode", "suite", "state_change", f"keyworld/{metric}"]].merge(
        b[["episode", f"keyworld/{metric}"]], on="episode", suffixes=("_rdp", "_uniform")
    )
    merged["gain"] = merged[f"keyworld/{metric}_rdp"] - merged[f"keyworld/{metric}_uniform"]
    return merged
