"""DVC stage ``report``: ``reports/index.html``, the run's results in one page a browser opens (kw.report.site).

dvc.yaml cmd: ``python stages/report.py <metrics.json> <timing.json> <claims.json> <prepared_dir> <keyframes_dir>
<rollout_dir> <dvclive_dir> <keyframe_figures_dir> <index.html> <media_dir>`` (params section ``report``). The page
gives the verdict and the comparison of methods, labelled videos of a few episodes per suite from the rollout
file, the timing table, the training curves (``<dvclive_dir>/train_*/plots/metrics/loss.tsv``, DVCLive's), the
detailed tables and the key-frame figures.
"""

import logging
from pathlib import Path

from kw.config import load_section, read_params
from kw.errors import InputError, run_stage
from kw.report.config import ReportConfig
from kw.report.site import provenance, write_index

TRAINING_STAGES = ("train_vae", "train_generator", "train_gap", "train_interp")
LOSS_CURVE = Path("plots") / "metrics" / "loss.tsv"  # in each stage's DVCLive folder


def main(argv: list) -> None:
    (
        metrics,
        timing,
        claims,
        prepared_dir,
        keyframes_dir,
        rollout_dir,
        live_dir,
        figures_dir,
        index_path,
        media_dir,
    ) = argv
    cfg = load_section(ReportConfig, "report")
    curves = {s: Path(live_dir) / s / LOSS_CURVE for s in TRAINING_STAGES}
    for path in (
        Path(metrics),
        Path(timing),
        Path(claims),
        Path(rollout_dir) / "rollout.h5",
        Path(prepared_dir) / "eval.h5",
        Path(keyframes_dir) / "eval.h5",
        *curves.values(),
    ):
        if not path.is_file():
            raise InputError(f"{path}: missing (run the stages before report: dvc repro)")
    stamp = f"profile {read_params().get('profile')}; {provenance('.')}; made by the report stage from {metrics}"
    summary = write_index(
        [metrics, timing],
        claims,
        Path(prepared_dir) / "eval.h5",
        Path(keyframes_dir) / "eval.h5",
        Path(rollout_dir) / "rollout.h5",
        curves,
        figures_dir,
        index_path,
        media_dir,
        cfg.videos_per_suite,
        cfg.scale,
        stamp,
    )
    logging.info("report: %s (%d videos, %d figures)", index_path, summary["videos"], summary["figures"])


if __name__ == "__main__":
    run_stage("report", main)
