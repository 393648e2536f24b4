"""DVC stage ``prepare``: LIBERO demos (task files or LeRobot datasets) -> 81-frame, 16 Hz, upright, resized
episodes per split.

dvc.yaml cmd: ``python stages/prepare.py <raw_dir> <out_dir> <metrics_json>``  (params sections ``prepare``,
``data.source`` (which reader) and ``data.lerobot`` (LeRobot column mapping))
Writes ``<out_dir>/{train,eval}.h5`` and ``<out_dir>/meta.json`` (counts in/out and drop reasons);
``<metrics_json>`` gets the counts and the measured throughput.
"""

import logging

from kw.config import load_section
from kw.data.config import DataConfig, PrepareConfig, raw_format
from kw.data.prepare import prepare_dataset
from kw.errors import run_stage
from kw.io import write_json


def main(argv: list) -> None:
    raw_dir, out_dir, metrics_path = argv
    cfg = load_section(PrepareConfig, "prepare")
    data = load_section(DataConfig, "data")
    meta = prepare_dataset(raw_dir, out_dir, cfg, raw_format(data.source), data.lerobot)
    write_json(metrics_path, {**meta["counts"], **{k: round(v, 3) for k, v in meta["timing"].items()}})
    logging.info(
        "kept %d of %d episodes (%.1f episodes/s)",
        meta["counts"]["episodes_out"],
        meta["counts"]["episodes_in"],
        meta["timing"]["episodes_in_per_s"],
    )


if __name__ == "__main__":
    run_stage("prepare", main)
