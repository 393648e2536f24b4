"""DVC stage ``simulate``: the embedded data source, written in LIBERO's HDF5 schema.

dvc.yaml cmd: ``python stages/simulate.py <out_dir>``  (params section ``simulate``)
Writes ``<out_dir>/<suite>/<TASK>_demo.hdf5`` for the five LIBERO suites and ``<out_dir>/meta.json``.
"""

import logging
import time

from kw.config import SimulateConfig, as_dict, load_section
from kw.data import procedural
from kw.io import atomic_path, write_json
from kw.stage import run_stage


def main(argv: list) -> None:
    (out_dir,) = argv
    cfg = load_section(SimulateConfig, "simulate")
    start = time.perf_counter()
    with atomic_path(out_dir, is_dir=True) as tmp:
        summary = procedural.generate(tmp, cfg)
        write_json(tmp / "meta.json", {"stage": "simulate", "params": as_dict(cfg), **summary})
    logging.info("wrote %d episodes in %d task files in %.1f s", summary["episodes"], len(summary["tasks"]),
                 time.perf_counter() - start)


if __name__ == "__main__":
    run_stage("simulate", main)
