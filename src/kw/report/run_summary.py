"""One run's results in tables, for ``reports/index.html``: the comparison of methods across suites, and the detailed
quality, diagnostic and timing tables (the findings in words: :mod:`kw.report.conclusion`).

Inputs are the flat metrics of ``metrics/eval.json`` + ``metrics/timing.json`` (``<row>/[<suite>/]<metric>`` keys,
``kw.evaluation.evaluate``) and the claims of ``metrics/claims.json`` (``[<suite>/]<a>-<b>/<metric>/{difference,
low,high}``). Overall keys (no suite) cover the held-out suites only; the seen-task suite is reported as itself.
"""

from __future__ import annotations

from typing import List, Mapping

import numpy as np
import pandas as pd

from kw.data.prepared_split import is_heldin, is_seen_goal, is_validation
from kw.evaluation.evaluate import ROWS, per_suite

QUALITY = ("psnr", "ssim", "object_accuracy", "placement_accuracy")
DIAGNOSTICS = (
    "keyworld/keyframe_psnr",
    "keyworld/keyframe_ssim",
    "keyworld/first_frame_psnr",
    "gap_rmse",
    "judge_gt_correct",
)
COMPONENTS = ("generate", "gap", "interpolate", "total")
ALL = "held-out suites"  # the overall means: the paper's four suites, not the seen-task one
METHODS = {
    "keyworld": "KeyWorld",
    "vae": "VAE ceiling",
    "oracle": "oracle key frames",
    "retrieval": "retrieval",
    "task_mean": "task mean",
    "static": "static",
}  # what each is: the page's note under the table
SUITES = {
    "libero_10": "two steps chained",
    "libero_goal": "new goals",
    "libero_object": "new target object",
    "libero_spatial": "target on a slot no cube stood on in training",
}


def suites(metrics: Mapping[str, float]) -> List[str]:
    """The suites the flat metrics cover: the held-out ones sorted, then the seen-task suite (``<suite>_heldin``),
    then the validation split (``<suite>_val``)."""
    return sorted(per_suite(dict(metrics)), key=lambda s: (is_seen_goal(s), is_validation(s), s))


def suite_label(suite: str) -> str:
    """A header a reader understands: ``libero_goal: new goals``, ``libero_90_heldin: seen tasks, new initial
    states``."""
    if suite == ALL:
        return "all held-out suites"
    what = (
        "seen tasks, new arrangements"
        if is_heldin(suite)
        else "validation: seen tasks, new arrangements (designs are chosen here)"
        if is_validation(suite)
        else SUITES.get(suite)
    )
    return f"{suite}: {what}" if what else suite


def key(row: str, suite: str, metric: str) -> str:
    """The flat key of ``row``'s ``metric`` in ``suite`` (``ALL``: overall); ``row`` may be empty."""
    return "/".join(p for p in (row, None if suite == ALL else suite, metric) if p)


def comparison_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """Rows = methods, columns = suites (all held-out first); each cell ``PSNR / SSIM / object accuracy`` (the
    accuracy left out where the run has none: real LIBERO), ``-`` where the method does not apply."""
    columns = [ALL, *suites(metrics)]
    cells = {}
    for row in ROWS:
        line = []
        for suite in columns:
            values = [metrics.get(key(row, suite, m)) for m in ("psnr", "ssim", "object_accuracy")]
            parts = [f"{v:.{d}f}" for v, d in zip(values, (2, 3, 2)) if v is not None]
            line.append(" / ".join(parts) if values[0] is not None else "-")
        cells[METHODS.get(row, row)] = line
    table = pd.DataFrame.from_dict(cells, orient="index", columns=[suite_label(s) for s in columns])
    return table[[c for c in table.columns if (table[c] != "-").any()]]


def quality_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """PSNR (dB), SSIM, object and placement accuracy: one row per (suite, method), overall first; NaN where a
    metric is not available (no object tracks: real LIBERO)."""
    index, rows = [], []
    for suite in [ALL, *suites(metrics)]:
        for row in ROWS:
            index.append((suite, row))
            rows.append([metrics.get(key(row, suite, m), np.nan) for m in QUALITY])
    return pd.DataFrame(rows, index=pd.MultiIndex.from_tuples(index, names=["suite", "method"]), columns=QUALITY)


def diagnostics_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """Where quality is lost, per suite (overall first): generated key frames against the true ones, the first
    generated frame against the conditioning frame, the gap estimator's RMSE (frames), the judge on true videos."""
    data = {}
    for name in DIAGNOSTICS:
        row, _, metric = name.rpartition("/")
        data[name] = [metrics.get(key(row, s, metric), np.nan) for s in [ALL, *suites(metrics)]]
    return pd.DataFrame(data, index=pd.Index([ALL, *suites(metrics)], name="suite"))


def timing_table(metrics: Mapping[str, float]) -> pd.DataFrame:
    """Seconds per episode by component (warm-up excluded), per suite and overall, and the share of gaps +
    interpolation in the total."""
    table = pd.DataFrame(
        {
            f"{c} (s)": [metrics.get(key("", s, f"time_{c}"), np.nan) for s in [ALL, *suites(metrics)]]
            for c in COMPONENTS
        },
        index=pd.Index([ALL, *suites(metrics)], name="suite"),
    )
    table["gap + interpolation share"] = (table["gap (s)"] + table["interpolate (s)"]) / table["total (s)"]
    return table
