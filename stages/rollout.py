"""DVC stage ``rollout``: text + first frame -> key frames -> gaps -> FILM -> full videos, per held-out episode.

dvc.yaml cmd: ``python stages/rollout.py <prepared_dir> <keyframes_dir> <vae_dir> <generator_dir> <gap_dir>
<interp_dir> <out_dir>`` (params section ``rollout``; the models' own config.json say how to rebuild
them). Also runs under ``accelerate launch`` (episodes split across processes, each writing a part file under
``checkpoints/rollout/`` that the main process merges).
"""

import logging

from kw.config import load_section
from kw.errors import run_stage
from kw.rollout.config import RolloutConfig
from kw.rollout.rollout import run


def main(argv: list) -> None:
    prepared_dir, keyframes_dir, vae_dir, generator_dir, gap_dir, interp_dir, out_dir = argv
    cfg = load_section(RolloutConfig, "rollout")
    models = {"vae": vae_dir, "generator": generator_dir, "gap": gap_dir, "interp": interp_dir}
    meta = run(prepared_dir, keyframes_dir, models, out_dir, cfg, parts_dir="checkpoints/rollout")
    if meta:
        logging.info(
            "rolled out %d episodes (%d key frames -> %d frames)", meta["episodes"], meta["keyframes"], meta["frames"]
        )


if __name__ == "__main__":
    run_stage("rollout", main)
