"""DVC stage ``train_interp``: the FILM interpolator on key-frame pairs and their true in-between frames.

dvc.yaml cmd: ``python stages/train_interp.py <prepared_dir> <keyframes_dir> <model_dir> <checkpoint_dir> <live_dir>``
(params section ``train_interp``). Starts from ``model.weights`` (a converted FILM checkpoint) when given; writes
the model folder and the DVCLive folder of per-step loss and learning rate; resumes from ``<checkpoint_dir>`` after
an interruption.
"""

import functools
import logging
from pathlib import Path

from kw.config import load_section
from kw.errors import run_stage
from kw.interp.config import TrainInterpConfig
from kw.interp.film import FILM, film_loss, load_film_weights
from kw.training.loop import seed_everything
from kw.training.run import save_untrained, train_and_save
from kw.training.samples import InterpolationTriplets


def main(argv: list) -> None:
    prepared_dir, keyframes_dir, model_dir, checkpoint_dir, live_dir = argv
    cfg = load_section(TrainInterpConfig, "train_interp")
    prepared, keyframes = Path(prepared_dir) / "train.h5", Path(keyframes_dir) / "train.h5"
    seed_everything(cfg.loop.seed)  # model initialisation
    model = load_film_weights(FILM(cfg.model), cfg.model.weights)
    loss = functools.partial(film_loss, ssim_weight=cfg.model.ssim_weight)
    triplets = InterpolationTriplets(prepared, keyframes)
    if len(triplets) == 0:  # keyframe_ratio=1.0: frame-to-frame needs no interpolator (rollout skips it)
        save_untrained(
            "train_interp",
            model,
            cfg.model,
            model_dir,
            live_dir,
            "every frame is a key frame (keyframe_ratio=1.0): nothing to interpolate",
        )
        return
    result = train_and_save(
        "train_interp",
        model,
        loss,
        triplets,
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
    run_stage("train_interp", main)
