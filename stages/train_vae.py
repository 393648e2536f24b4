"""DVC stage ``train_vae``: the small CogVideoX VAE the tiny generator works in (trained once, for every key-frame
budget; with ``train_vae.model.pretrained`` set, the checkpoint's VAE is used and nothing is trained).

dvc.yaml cmd: ``python stages/train_vae.py <prepared_dir> <model_dir> <checkpoint_dir> <live_dir>``
(params section ``train_vae``).
"""

import logging

from kw.config import load_section
from kw.errors import run_stage
from kw.generator.config import TrainVaeConfig
from kw.generator.train import train_vae


def main(argv: list) -> None:
    prepared_dir, model_dir, checkpoint_dir, live_dir = argv
    summary = train_vae(prepared_dir, model_dir, checkpoint_dir, live_dir, load_section(TrainVaeConfig, "train_vae"))
    logging.info("train_vae: %s", summary)


if __name__ == "__main__":
    run_stage("train_vae", main)
