"""DVC stage ``train_generator``: the CogVideoX image-to-video transformer on key-frame clips (text + first frame).
At ``keyframe_ratio=1.0`` the clips are whole 81-frame episodes: the frame-to-frame baseline.

dvc.yaml cmd: ``python stages/train_generator.py <prepared_dir> <keyframes_dir> <vae_dir> <model_dir>
<checkpoint_dir> <live_dir> <raw_root>`` (params section ``train_generator`` and ``train_vae.model``, which says
where the VAE comes from; the raw files' cameras place the end effector for ``train_generator.model.path``).
"""

import logging

from kw.config import load_section
from kw.errors import run_stage
from kw.generator.config import TrainGeneratorConfig, VaeConfig
from kw.generator.train import train_generator


def main(argv: list) -> None:
    prepared_dir, keyframes_dir, vae_dir, model_dir, checkpoint_dir, live_dir, raw_root = argv
    cfg = load_section(TrainGeneratorConfig, "train_generator")
    vae_cfg = load_section(VaeConfig, "train_vae.model")
    summary = train_generator(
        prepared_dir, keyframes_dir, vae_dir, model_dir, checkpoint_dir, live_dir, cfg, vae_cfg, raw_root
    )
    logging.info("train_generator: %s", summary)


if __name__ == "__main__":
    run_stage("train_generator", main)
