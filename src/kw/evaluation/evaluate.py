"""Evaluation (paper section 4 and appendix E): every rolled-out video against its ground truth.

Rows: ``keyworld`` (the pipeline's answer), ``vae`` (true key frames through the VAE, then learned gaps + FILM: the
ceiling of anything that goes through the VAE), ``oracle`` (true key frames + learned gaps + FILM: the interpolator's
ceiling), ``retrieval`` and ``task_mean`` (the training set as a lookup table, no generator: ``kw.rollout.references``;
task_mean only on seen tasks) and ``static`` (the first frame repeated: the floor a world model must beat). Overall
means are over the held-out suites; the seen-task suite (``<suite>_heldin``: new initial states of training tasks) is
reported on its own. Where the generator loses quality: ``keyworld/keyframe_psnr`` / ``keyframe_ssim`` (generated key
frames against the true frames at the true key-frame indices) and ``keyworld/first_frame_psnr`` (the generated first
frame against the conditioning frame), beside ``keyworld/given_first_frame`` (the share of videos whose frame 0 is the
given frame exactly, what the pipeline's step 2 guarantees). Per row, per held-out suite and overall: PSNR and SSIM over
the predicted frames 1..F-1, object-level accuracy (the right objects moved, ``kw.evaluation.judge``) and placement
accuracy (and they ended on their destinations). Beside them: the judge's own accuracy on the ground-truth videos, the
gap estimator's RMSE in frames on true key frames (appendix E), and the mean time per component and episode (Table 1).
Metrics go to flat JSON (``<row>/<metric>``, ``<row>/<suite>/<metric>``) for ``dvc metrics``, in two files: what is
computed (quality, accuracy, gap RMSE: a function of the inputs) and what is measured (``time_*`` seconds, which change
on every run; :func:`split_timing`), so that ``dvc metrics diff`` and ``dvc exp show --only-changed`` between two runs
show quality first. One CSV row per episode (with the trajectory complexity of Figure 3) goes to the reports.

**The conditioning frame is not scored.** Frame 0 is the input every row is given (the static row is nothing but
that frame), so PSNR and SSIM of every row, and ``keyframe_psnr`` / ``keyframe_ssim``, are taken over the frames a
row predicts: frames 1..F-1 (key frames 1..K-1). Scored in, an identical frame gives infinite PSNR, capped at 100 dB,
and inflates whichever row copies the input most (the static row by ~1 dB at F = 81). How well the generator
reproduces the input it was given is its own metric, ``first_frame_psnr``. The oracle row's key frames are the
true ones by definition: where the gap estimator places one exactly, that frame scores the cap.

The judge needs what the simulator records (``object_positions``, ``cameras``, ``obj_of_interest``); for files
without them (real LIBERO) the object metrics are left out, and the reason is logged and written into
``summary.md`` (:data:`NOT_JUDGED`), with the manual check that replaces them (``kw.report.manual_check``).
"""

from __future__ import annotations

import json
import logging
from collections import defaultdict
from pathlib import Path
from typing import Dict, List, Optional

import h5py
import numpy as np
import pandas as pd

from kw.data.cameras import project
from kw.data.prepared_split import PreparedDataset, is_seen_goal
from kw.evaluation.intervals import Comparison, compare_rows
from kw.evaluation.judge import judge
from kw.evaluation.quality import PSNR_CAP, psnr, video_psnr, video_ssim
from kw.io import open_h5
from kw.keyframes.selection import read_keyframes

log = logging.getLogger(__name__)
ROWS = ("keyworld", "vae", "oracle", "retrieval", "task_mean", "static")
NOT_JUDGED = (
    "Object-level and placement accuracy: not available. The raw files hold no object tracks "
    "(object_positions, cameras, obj_of_interest), as real LIBERO's do not, so the judge cannot run. "
    "Check them by hand: `kw manual-check export --output manual_check`, fill manual_check/labels.csv, then "
    "`kw manual-check score manual_check/labels.csv` (writes metrics/manual_check.json)."
)


def judge_inputs(raw_dir: Path, source: str, demo: str, steps: np.ndarray, size) -> Optional[dict]:
    """Cube names and start pixels, targets and destination pixels for one episode, or None if not recorded."""
    path = raw_dir / source
    if not path.is_file():
        return None
    with h5py.File(path, "r") as f:
        attrs, group = f["data"].attrs, f["data"][demo]
        if (
            not all(k in attrs for k in ("cameras", "object_names", "obj_of_interest"))
            or "object_positions" not in group
        ):
            return None
        camera = json.loads(attrs["cameras"])["agentview_rgb"]
        names = json.loads(attrs["object_names"])
        interest = json.loads(attrs["obj_of_interest"])
        positions = group["object_positions"][()]
    cam_size = (int(round(2 * camera["K"][1][2])), int(round(2 * camera["K"][0][2])))
    w2p = np.array(camera["world_to_pixel"])
    cubes = [n for n in names if n.endswith("_cube")]
    start = project(w2p, positions[steps[0], [names.index(c) for c in cubes]], cam_size, size)
    dests = interest[1::2]
    dest = project(w2p, positions[steps[-1], [names.index(d) for d in dests]], cam_size, size)
    return {"cubes": cubes, "start": start, "targets": interest[0::2], "dest": dest}


def predicted_quality(video: np.ndarray, truth: np.ndarray) -> Dict[str, float]:
    """PSNR and SSIM of ``video (F, H, W, 3) uint8`` against ``truth`` over the predicted frames 1..F-1 (frame 0
    is the conditioning frame: not scored, see the module docstring)."""
    return {"psnr": video_psnr(video[1:], truth[1:]), "ssim": video_ssim(video[1:], truth[1:])}


def keyframe_quality(generated: np.ndarray, truth: np.ndarray, keys: np.ndarray) -> Dict[str, float]:
    """Where the generator loses quality, before gaps and interpolation: ``generated (K, H, W, 3) uint8`` key
    frames 1..K-1 against the true frames at the true key-frame indices ``keys[1:]`` of ``truth (F, H, W, 3)``,
    and the generated clip's first frame against the conditioning frame it was given (``truth[0]``)."""
    return {
        "keyworld/keyframe_psnr": video_psnr(generated[1:], truth[keys[1:]]),
        "keyworld/keyframe_ssim": video_ssim(generated[1:], truth[keys[1:]]),
        "keyworld/first_frame_psnr": min(psnr(generated[0], truth[0]), PSNR_CAP),
    }


def evaluate(
    rollout_file: str | Path,
    prepared_eval: str | Path,
    keyframes_eval: str | Path,
    keyframes_meta: dict,
    raw_dir: str | Path,
) -> tuple:
    """Returns ``(metrics, episodes)``: the flat metrics dict and a per-episode DataFrame."""
    raw_dir = Path(raw_dir)
    truth_keys = read_keyframes(keyframes_eval).indices
    rows: List[dict] = []
    judged = True
    with open_h5(rollout_file, "rollout", keys=("episode",)) as ro, PreparedDataset(prepared_eval) as ds:
        episodes = ro["episode"][()]
        states = ds.state_vectors(keyframes_meta["params"]["state_keys"])
        mean, std = (np.array(keyframes_meta["normalisation"][m]) for m in ("mean", "std"))
        for i, e in enumerate(episodes):
            ep = ds[int(e)]
            truth = ep.frames
            videos = {
                "keyworld": ro["keyworld"][i],
                "vae": ro["vae"][i],
                "oracle": ro["oracle"][i],
                "static": np.repeat(truth[:1], len(truth), axis=0),
            }
            if "retrieval" in ro:  # the reference rows (absent when the rollout had no training split)
                videos["retrieval"] = ro["retrieval"][i]
                if ro["task_mean_valid"][i]:
                    videos["task_mean"] = ro["task_mean"][i]
            z = (states[e] - mean) / std
            row = {
                "episode": int(e),
                "suite": ep.suite,
                "instruction": ep.instruction,
                "state_change": float(np.abs(np.diff(z, axis=0)).sum()),
                "gap_rmse": float(np.sqrt(np.mean((ro["oracle_gaps"][i] - np.diff(truth_keys[e])) ** 2))),
            }
            row.update(keyframe_quality(ro["raw_keyframes"][i], truth, truth_keys[e]))
            # 1 where the video starts from the given frame exactly (the pipeline puts it there), whatever the
            # generator's own copy of it scores (first_frame_psnr)
            row["keyworld/given_first_frame"] = float(np.array_equal(videos["keyworld"][0], truth[0]))
            for c in ("generate", "gap", "interpolate", "total"):
                row[f"time_{c}"] = float(ro[f"time_{c}"][i])
            inputs = judge_inputs(raw_dir, ep.source, ep.demo, ep.steps, truth.shape[1:3])
            judged = judged and inputs is not None
            if inputs is not None:
                gt = judge(truth, inputs["cubes"], inputs["start"], inputs["targets"], inputs["dest"], truth[0])
                row["judge_gt_correct"], row["judge_gt_placed"] = float(gt.correct), float(gt.placed)
            for name, video in videos.items():
                row.update({f"{name}/{k}": v for k, v in predicted_quality(video, truth).items()})
                if inputs is not None:
                    v = judge(video, inputs["cubes"], inputs["start"], inputs["targets"], inputs["dest"], truth[0])
                    row[f"{name}/object_accuracy"] = float(v.correct)
                    row[f"{name}/placement_accuracy"] = float(v.placed)
            rows.append(row)
    if not judged:
        log.warning(NOT_JUDGED)
    table = pd.DataFrame(rows)
    return summarise(table), table


def summarise(table: pd.DataFrame) -> Dict[str, float]:
    """Means per suite and overall of every numeric column, as flat ``<row>/[<suite>/]<metric>`` keys, and each
    suite's episode count (``<suite>/episodes``; ``episodes``: the held-out suites'). Overall means are over the
    held-out suites alone: the seen-task suite (``<suite>_heldin``) and the validation split
    (``<suite>_val``) are reported only as themselves."""
    held_out = table[~table["suite"].map(is_seen_goal)]
    metrics: Dict[str, float] = {"episodes": int(len(held_out))}
    numeric = [c for c in table.columns if c not in ("episode", "suite", "instruction")]
    groups = [("", held_out)] + [(f"{suite}/", part) for suite, part in table.groupby("suite", sort=True)]
    for prefix, part in groups:
        if prefix:
            metrics[f"{prefix}episodes"] = int(len(part))
        for col in numeric:
            values = part[col].dropna()
            if len(values) == 0:
                continue
            row, _, metric = col.rpartition("/")
            key = f"{row}/{prefix}{metric}" if row else f"{prefix}{metric}"
            metrics[key] = round(float(values.mean()), 6)
    total = metrics.get("time_total")
    if total:
        metrics["time_share_gap_interpolate"] = round((metrics["time_gap"] + metrics["time_interpolate"]) / total, 6)
    return metrics


IN_RUN_CLAIMS = (("keyworld", "static"), ("keyworld", "retrieval"), ("keyworld", "task_mean"))
HELD_OUT = "held-out suites"


def comparisons(table: pd.DataFrame) -> pd.DataFrame:
    """The run's claims with their paired bootstrap intervals (:mod:`kw.evaluation.intervals`): keyworld against
    static, retrieval and task_mean, per metric, over the held-out suites together and per suite."""
    groups = {HELD_OUT: ~table["suite"].map(is_seen_goal)}
    groups.update({suite: table["suite"] == suite for suite in sorted(table["suite"].unique())})
    return compare_rows(table, IN_RUN_CLAIMS, groups)


def claims_metrics(claims: pd.DataFrame) -> Dict[str, float]:
    """The claims as flat metrics (``metrics/claims.json``, so ``dvc metrics diff`` and the docs' number test see
    them): ``[<suite>/]<a>-<b>/<metric>/{difference,low,high}``, no suite prefix for the held-out suites together."""
    out: Dict[str, float] = {}
    for c in claims.itertuples():
        prefix = "" if c.group == HELD_OUT else f"{c.group}/"
        for part in ("difference", "low", "high"):
            out[f"{prefix}{c.a}-{c.b}/{c.metric}/{part}"] = round(float(getattr(c, part)), 6)
    return out


def comparison_table(claims: pd.DataFrame) -> str:
    """Markdown: each claim as ``difference [low, high]`` (``not significant`` where the interval holds 0)."""
    if claims.empty:
        return ""
    lines = [
        "## Claims, with paired bootstrap 95% intervals over episodes",
        "",
        "| group | comparison | metric | difference [95% interval] | episodes |",
        "|---|---|---|---|---|",
    ]
    for c in claims.itertuples():
        text = Comparison(c.difference, c.low, c.high, c.episodes).describe(3 if c.metric != "psnr" else 2)
        lines.append(f"| {c.group} | {c.a} - {c.b} | {c.metric} | {text} | {c.episodes} |")
    return "\n".join(lines) + "\n"


def is_timing(key: str) -> bool:
    """A measured time (``time_*``, ``<suite>/time_*``, ``time_share_*``), not a computed metric."""
    return key.rpartition("/")[2].startswith("time_")


def split_timing(metrics: Dict[str, float]) -> tuple:
    """``(computed, timing)``: the flat metrics without and with only the measured times."""
    return ({k: v for k, v in metrics.items() if not is_timing(k)}, {k: v for k, v in metrics.items() if is_timing(k)})


def per_suite(metrics: Dict[str, float]) -> Dict[str, Dict[str, float]]:
    """``{suite: {key: value}}`` view of the flat metrics (for tables)."""
    out: Dict[str, Dict[str, float]] = defaultdict(dict)
    for key, value in metrics.items():
        parts = key.split("/")
        if len(parts) == 3:
            out[parts[1]][f"{parts[0]}/{parts[2]}"] = value
    return dict(out)


def summary_table(metrics: Dict[str, float]) -> str:
    """Markdown: one row per method, columns per metric, for every suite and overall."""
    lines = [f"# Evaluation (K = {metrics.get('keyframes')}, {metrics.get('episodes')} episodes)", ""]
    names = ("psnr", "ssim", "object_accuracy", "placement_accuracy")
    suites = [""] + sorted(per_suite(metrics))
    for suite in suites:
        prefix = f"{suite}/" if suite else ""
        lines += [
            f"## {suite or 'all suites'}",
            "",
            "| method | " + " | ".join(names) + " |",
            "|---|" + "---|" * len(names),
        ]
        for row in ROWS:
            cells = [metrics.get(f"{row}/{prefix}{n}") for n in names]
            lines.append(f"| {row} | " + " | ".join("-" if c is None else f"{c:.4g}" for c in cells) + " |")
        extra = [(k, metrics.get(f"{prefix}{k}")) for k in ("judge_gt_correct", "gap_rmse", "time_total")]
        lines += ["", ", ".join(f"{k} = {v:.4g}" for k, v in extra if v is not None), ""]
    if "keyworld/object_accuracy" not in metrics:
        lines += [NOT_JUDGED, ""]
    return "\n".join(lines) + "\n"
