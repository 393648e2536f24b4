"""DVC stage ``train_gap``: the gap estimator on consecutive key-frame pairs of the training split.

dvc.yaml cmd: ``python stages/train_gap.py <prepared_dir> <keyframes_dir> <model_dir> <checkpoint_dir> <live_dir>``
(params section ``train_gap``). Writes the model folder (``model.safetensors``, ``config.json``, ``meta.json``,
``loss.png``) and the DVCLive folder of per-step loss and learning rate; resumes from ``<checkpoint_dir>`` after an
interruption.
"""

import logging
from pathlib import Path

from kw.config import load_section
from kw.errors import run_stage
from kw.gaps.config import TrainGapConfig
from kw.gaps.model import GapEstimator, gap_loss, portable_kernels
from kw.training.loop import seed_everything
from kw.training.run import train_and_save
from kw.training.samples import GapPairs


def main(argv: list) -> None:
    prepared_dir, keyframes_dir, model_dir, checkpoint_dir, live_dir = argv
    cfg = load_section(TrainGapConfig, "train_gap")
    prepared, keyframes = Path(prepared_dir) / "train.h5", Path(keyframes_dir) / "train.h5"
    seed_everything(cfg.loop.seed)  # model initialisation
    dataset = GapPairs(prepared, keyframes)
    with portable_kernels():  # the backward passes too: weights that do not depend on the CPU (kw.gaps.model)
        result = train_and_save(
            "train_gap",
            GapEstimator(cfg.model),
            gap_loss,
            dataset,
            cfg.model,
            cfg.loop,
            [prepared, keyframes],
            model_dir,
            checkpoint_dir,
            live_dir,
        )
    logging.info(
        "trained %d steps (resumed from %d) in %.1f s, final loss %.4g",
        result.steps,
        result.resumed_from,
        result.seconds,
        result.losses[-1]["loss"],
    )


if __name__ == "__main__":
    run_stage("train_gap", main)
