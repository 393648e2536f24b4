"""DVC stage ``simulate``: the embedded data source, written in LIBERO's HDF5 schema.

dvc.yaml cmd: ``python stages/simulate.py <out_dir> <sheets_dir> <metrics.json>``  (params section ``simulate``)
Writes ``<out_dir>/<suite>/<TASK>_demo.hdf5`` for the five LIBERO suites and ``<out_dir>/meta.json`` (counts and
per-task success rates: deterministic), one contact sheet per task under ``<sheets_dir>``, and the run's wall
time, throughput and size on disk in ``<metrics.json>`` (kept apart: they differ between runs).
"""

import logging
import time

from kw.config import as_dict, load_section
from kw.errors import run_stage
from kw.io import atomic_path, tree_size, write_json
from kw.readers.libero import LIBERO_SUITES
from kw.simulation import procedural
from kw.simulation.config import SimulateConfig
from kw.simulation.task_sheets import write_contact_sheets


def generate(out_dir, cfg: SimulateConfig) -> dict:
    if cfg.backend == "procedural":
        return procedural.generate(out_dir, cfg)
    from kw.simulation import simulate  # the robosuite backend needs the optional `sim` extra

    return simulate.generate(out_dir, cfg)


def main(argv: list) -> None:
    out_dir, sheets_dir, metrics_path = argv
    cfg = load_section(SimulateConfig, "simulate")
    start = time.perf_counter()
    with atomic_path(out_dir, is_dir=True) as tmp:
        summary = generate(tmp, cfg)
        write_json(tmp / "meta.json", {"stage": "simulate", "params": as_dict(cfg), **summary})
        seconds = time.perf_counter() - start
        with atomic_path(sheets_dir, is_dir=True) as sheets:
            write_contact_sheets(tmp, LIBERO_SUITES, sheets)
        size = tree_size(tmp)
    arrangements = summary.get("arrangements", {})  # distinct object arrangements per suite (robosuite backend)
    write_json(
        metrics_path,
        {
            "simulate_episodes": summary["episodes"],
            "simulate_seconds": round(seconds, 1),
            "simulate_episodes_per_minute": round(60 * summary["episodes"] / seconds, 1),
            "simulate_megabytes": round(size / 2**20, 1),
            **({"train_arrangements": arrangements["libero_90"]} if "libero_90" in arrangements else {}),
            **{f"{suite}/arrangements": n for suite, n in arrangements.items()},
        },
    )
    logging.info(
        "wrote %d episodes in %d task files in %.1f s (%.1f MB)",
        summary["episodes"],
        len(summary["tasks"]),
        seconds,
        size / 2**20,
    )


if __name__ == "__main__":
    run_stage("simulate", main)
