"""DVC stage ``evaluate``: PSNR, SSIM, object-level and placement accuracy, gap RMSE and timing, per held-out suite.

dvc.yaml cmd: ``python stages/evaluate.py <raw_dir> <prepared_dir> <keyframes_dir> <rollout_dir> <metrics.json>
<timing.json> <claims.json> <reports_dir>`` (no params: what it measures is fixed; what it measures follows from
upstream params). Writes the flat metrics file (quality), the timing file (seconds per component), the claims file
(paired differences with their 95% intervals) and
``<reports_dir>/episodes.csv`` (one row per episode), ``comparisons.csv`` (the run's claims with paired bootstrap
intervals) and ``summary.md`` (a table per suite, then the claims).
"""

import logging
from pathlib import Path

from kw.errors import run_stage
from kw.evaluation.evaluate import claims_metrics, comparison_table, comparisons, evaluate, split_timing, summary_table
from kw.io import atomic_path, read_json, write_json


def main(argv: list) -> None:
    raw_dir, prepared_dir, keyframes_dir, rollout_dir, metrics_path, timing_path, claims_path, reports_dir = argv
    keyframes_meta = read_json(Path(keyframes_dir) / "meta.json")
    metrics, episodes = evaluate(
        Path(rollout_dir) / "rollout.h5",
        Path(prepared_dir) / "eval.h5",
        Path(keyframes_dir) / "eval.h5",
        keyframes_meta,
        raw_dir,
    )
    metrics = {"keyframes": keyframes_meta["k"], **metrics}
    with atomic_path(reports_dir, is_dir=True) as tmp:
        episodes.to_csv(tmp / "episodes.csv", index=False, float_format="%.6g")
        claims = comparisons(episodes)
        claims.to_csv(tmp / "comparisons.csv", index=False, float_format="%.6g")
        (tmp / "summary.md").write_text(summary_table(metrics) + "\n" + comparison_table(claims))
    computed, timing = split_timing(metrics)
    write_json(timing_path, timing)
    write_json(metrics_path, computed)
    write_json(claims_path, claims_metrics(claims))
    logging.info(
        "K=%d: keyworld PSNR %.2f / SSIM %.3f / object accuracy %s (static PSNR %.2f)",
        metrics["keyframes"],
        metrics["keyworld/psnr"],
        metrics["keyworld/ssim"],
        metrics.get("keyworld/object_accuracy"),
        metrics["static/psnr"],
    )


if __name__ == "__main__":
    run_stage("evaluate", main)
