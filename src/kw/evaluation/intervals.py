"""Paired bootstrap intervals for every comparison the project states ("A beats B on PSNR").

Two rows scored on the same episodes are compared through their per-episode differences ``a - b``: the mean
difference and its 95% percentile interval from ``scipy.stats.bootstrap`` (paired resampling of episodes, a fixed
seed, so the interval is a function of the scores). An interval that holds 0 is *not significant*: the data do
not say which row is better. Conventions: scores ``(N,) float`` per episode, NaN where a row was not scored (those
episodes are left out of that comparison).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterable, List, Sequence, Tuple

import numpy as np
import pandas as pd

CONFIDENCE = 0.95
RESAMPLES = 9999
SEED = 0
METRICS = ("psnr", "ssim", "object_accuracy", "placement_accuracy")


@dataclass(frozen=True)
class Comparison:
    """``a - b`` over ``episodes`` paired episodes: its mean and the bootstrap interval ``[low, high]``."""

    difference: float
    low: float
    high: float
    episodes: int

    @property
    def significant(self) -> bool:
        return bool(self.low > 0 or self.high < 0)

    def describe(self, digits: int = 2) -> str:
        """``+0.56 [0.31, 0.80]``, with ``not significant`` when the interval holds 0."""
        text = f"{self.difference:+.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"
        return text if self.significant else f"{text}, not significant"


def paired(
    a: Sequence[float], b: Sequence[float], confidence: float = CONFIDENCE, resamples: int = RESAMPLES, seed: int = SEED
) -> Comparison:
    """Mean of ``a - b`` with its paired bootstrap interval; episodes where either is NaN are left out. With fewer
    than 2 episodes, or identical differences, the interval is the difference itself."""
    from scipy.stats import bootstrap

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    keep = ~(np.isnan(a) | np.isnan(b))
    diff = a[keep] - b[keep]
    if len(diff) == 0:
        return Comparison(float("nan"), float("nan"), float("nan"), 0)
    mean = float(diff.mean())
    if len(diff) < 2 or np.ptp(diff) == 0:
        return Comparison(mean, mean, mean, len(diff))
    result = bootstrap(
        (diff,),
        np.mean,
        confidence_level=confidence,
        n_resamples=resamples,
        method="percentile",
        random_state=np.random.default_rng(seed),
        vectorized=True,
    )
    ci = result.confidence_interval
    return Comparison(mean, float(ci.low), float(ci.high), len(diff))


def compare_rows(
    table: pd.DataFrame,
    pairs: Iterable[Tuple[str, str]],
    groups: Dict[str, pd.Series],
    metrics: Sequence[str] = METRICS,
) -> pd.DataFrame:
    """One line per (group, a, b, metric): the paired comparison of columns ``<a>/<metric>`` and ``<b>/<metric>``
    of the per-episode ``table``, over the episodes each boolean mask of ``groups`` selects."""
    lines: List[dict] = []
    for group, mask in groups.items():
        part = table[mask]
        for a, b in pairs:
            for metric in metrics:
                ca, cb = f"{a}/{metric}", f"{b}/{metric}"
                if ca not in part or cb not in part:
                    continue
                c = paired(part[ca], part[cb])
                if c.episodes == 0:
                    continue
                lines.append(
                    {
                        "group": group,
                        "a": a,
                        "b": b,
                        "metric": metric,
                        "difference": c.difference,
                        "low": c.low,
                        "high": c.high,
                        "episodes": c.episodes,
                        "significant": c.significant,
                    }
                )
    return pd.DataFrame(lines)
