"""Object-level accuracy by hand, as the paper measures it on real videos: export labelled videos and a CSV to fill,
then read the filled CSV back as metrics.

Real LIBERO files hold no object tracks, so ``kw.evaluation.judge`` cannot say whether the right object moved; the
evaluate stage then leaves the object rows out (``summary.md`` says why). The workflow instead:

1. ``kw manual-check export --per-suite 5 --output manual_check`` writes, for the first ``per_suite`` rolled-out
   episodes of each held-out suite, ``<suite>_<n>.mp4`` (ground truth | KeyWorld, labelled, the key frames marked
   on a timeline) and ``labels.csv``: one row per video, column ``correct_object`` empty.
2. A person watches each video and writes ``yes`` or ``no`` in ``correct_object`` (did KeyWorld move the object
   the instruction names?).
3. ``kw manual-check score manual_check/labels.csv`` checks that ``data/rollout/rollout.h5`` is still the rollout
   the videos came from (``export.json`` holds its MD5), then writes ``metrics/manual_check.json``:
   ``keyworld/object_accuracy`` overall and ``keyworld/<suite>/object_accuracy`` per suite (the share of ``yes``),
   and ``episodes``; ``dvc metrics show metrics/manual_check.json`` shows it, and committing it puts it beside
   the run's other metrics.

Conventions: episode numbers are rows of ``data/prepared/eval.h5``; videos ``(F, H, W, 3) uint8`` RGB, upright.
An existing export is never overwritten (it may hold a person's answers). ``score`` takes only a sheet beside its
export record, and only the exported videos, once each and as exported (``export.json`` lists them): a sheet of
one answered row is not a result.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict

import numpy as np
import pandas as pd

from kw.data.prepared_split import is_seen_goal
from kw.errors import InputError

LABELS = "labels.csv"
EXPORT = "export.json"  # beside labels.csv: the rollout file the videos came from, and its MD5
ANSWER = "correct_object"
COLUMNS = ("video", "episode", "suite", "task", "demo", "instruction", ANSWER)
YES, NO = ("yes", "y", "1", "true"), ("no", "n", "0", "false")
MAX_SCALE = 8  # the videos' enlargement: 8x of 128 px is 1024 px a panel; more runs out of memory
EXPORTED = ("video", "episode", "suite")  # what export.json records of each row, to check the filled sheet against


def export(
    prepared_eval: str | Path, rollout_file: str | Path, out_dir: str | Path, per_suite: int = 5, scale: int = 3
) -> pd.DataFrame:
    """Write the videos and ``labels.csv`` (answers empty) into ``out_dir`` (a new folder); return the table."""
    from kw.data.prepared_split import PreparedDataset
    from kw.io import atomic_path, file_digest, open_h5, write_json
    from kw.report.site import episodes_per_suite
    from kw.visual.video import labelled_panels, write_h264

    out_dir = Path(out_dir)
    if out_dir.exists():
        raise InputError(f"{out_dir}: already exists (it may hold filled answers); choose another --out or move it")
    if per_suite < 1:
        raise InputError(f"--per-suite={per_suite}: must be >= 1")
    if not 1 <= scale <= MAX_SCALE:
        raise InputError(f"--scale={scale}: must be in [1, {MAX_SCALE}] (the videos' enlargement)")
    for path, what in ((prepared_eval, "prepared eval split"), (rollout_file, "rollout file")):
        if not Path(path).is_file():
            raise InputError(f"{path}: {what} not found (run `dvc repro rollout` first)")
    rows = []
    with (
        atomic_path(out_dir, is_dir=True) as tmp,
        open_h5(rollout_file, "rollout file", ("episode", "keyworld", "gaps")) as ro,
        PreparedDataset(prepared_eval) as ds,
    ):
        episodes = [int(e) for e in ro["episode"][()]]
        if episodes and max(episodes) >= len(ds):
            raise InputError(
                f"{prepared_eval}: holds {len(ds)} episodes, but {rollout_file} rolled out episode "
                f"{max(episodes)}: pass the evaluation split the rollout was made from (eval.h5)"
            )
        columns = {name: ds.column(name) for name in ("suite", "task", "demo", "instruction")}
        for suite, picks in episodes_per_suite([columns["suite"][e] for e in episodes], per_suite).items():
            for n, i in enumerate(picks):
                e = episodes[i]
                positions = np.concatenate([[0], np.cumsum(ro["gaps"][i])])
                video = labelled_panels(
                    [ds.frames(e), ro["keyworld"][i]],
                    ["ground truth", "KeyWorld"],
                    scale=scale,
                    keyframes=[None, positions],
                )  # KeyWorld's key frames
                name = f"{suite}_{n}.mp4"
                write_h264(tmp / name, video, ds.fps)
                rows.append({"video": name, "episode": e, **{k: v[e] for k, v in columns.items()}, ANSWER: ""})
        table = pd.DataFrame(rows, columns=list(COLUMNS))
        table.to_csv(tmp / LABELS, index=False)
        write_json(
            tmp / EXPORT,
            {
                "rollout": str(rollout_file),
                "rollout_md5": file_digest(rollout_file),
                "videos": [{k: r[k] for k in EXPORTED} for r in rows],
            },
        )
    return table


def _answer(value, path: Path, line: int, row: pd.Series) -> float:
    text = "" if pd.isna(value) else str(value).strip().lower()
    if text in YES:
        return 1.0
    if text in NO:
        return 0.0
    where = f"{path}: line {line} (episode {row['episode']}, {row['suite']}, {row['video']})"
    if not text:
        raise InputError(f"{where}: {ANSWER} is empty; write yes or no")
    raise InputError(f"{where}: {ANSWER}={value!r}; expected yes or no")


def read_export(labels_csv: str | Path) -> dict:
    """The export record beside ``labels_csv``: the rollout's MD5 and the exported videos. Missing, not a regular
    file (e.g. a link to ``/dev/null``), corrupt or listing no video is an error naming it: without the list, a
    sheet cut to one answered row would score as a result."""
    from kw.io import read_json

    record = Path(labels_csv).parent / EXPORT
    again = "export again into a new folder (`kw manual-check export`) and answer its sheet"
    if not record.exists():
        raise InputError(
            f"{record}: missing beside {Path(labels_csv).name} (it lists the exported videos the "
            f"answers are checked against); {again}"
        )
    if not record.resolve().is_file():
        raise InputError(f"{record}: not a regular file; {again}")
    made = read_json(record)
    videos = made.get("videos") if isinstance(made, dict) else None
    if (
        not isinstance(made, dict)
        or not isinstance(made.get("rollout_md5"), str)
        or not isinstance(videos, list)
        or not all(isinstance(v, dict) and set(EXPORTED) <= set(v) for v in videos)
    ):
        raise InputError(
            f"{record}: not an export record (expected rollout_md5 and videos with "
            f"{', '.join(EXPORTED)}); it was edited or cut: {again}"
        )
    if not videos:
        raise InputError(f"{record}: lists no exported video; {again}")
    return made


def check_rollout(labels_csv: str | Path, rollout_file: str | Path) -> None:
    """An error if the videos beside ``labels_csv`` were exported from another rollout than ``rollout_file`` (the
    answers would score a model that no longer exists), or if ``rollout_file`` is not there to check."""
    from kw.io import file_digest

    made_from = read_export(labels_csv)
    if not Path(rollout_file).is_file():
        raise InputError(
            f"{rollout_file}: rollout file not found, so the videos cannot be checked against it "
            "(--rollout names the folder of the rollout they were exported from)"
        )
    if made_from["rollout_md5"] != file_digest(rollout_file):
        raise InputError(
            f"{labels_csv}: its videos were exported from another rollout than {rollout_file} (rerun "
            "since?): export again, or pass the rollout they came from"
        )


def check_rows(table: pd.DataFrame, path: Path, made: dict) -> None:
    """One row per exported video, each as exported: a duplicated, foreign, changed or missing row is an error
    naming its line (an accuracy over the wrong episodes would look like a result)."""
    first_line: Dict[str, int] = {}
    exported = {v["video"]: v for v in made["videos"]}
    for i, row in table.iterrows():
        line, video = i + 2, row["video"]  # line 1 is the header
        if video in first_line:
            raise InputError(
                f"{path}: line {line}: video {video!r} again (first on line {first_line[video]}); one row per video"
            )
        first_line[video] = line
        if video not in exported:
            raise InputError(
                f"{path}: line {line}: video {video!r} was not exported ({EXPORT} lists "
                f"{len(exported)}); remove the row"
            )
        want = exported[video]
        if (str(row["episode"]), row["suite"]) != (str(want["episode"]), want["suite"]):
            raise InputError(
                f"{path}: line {line}: {video} was exported as episode {want['episode']} of "
                f"{want['suite']}, not episode {row['episode']} of {row['suite']}"
            )
    missing = [v for v in exported if v not in first_line]
    if missing:
        raise InputError(
            f"{path}: {len(missing)} of the {len(exported)} exported videos have no row (first: "
            f"{missing[0]}); restore them from the export and answer them"
        )


def _existing_sheet(labels_csv: str | Path) -> Path:
    path = Path(labels_csv)
    if not path.is_file():
        raise InputError(f"{path}: not found (write it with `kw manual-check export`)")
    return path


def score(labels_csv: str | Path) -> Dict[str, float]:
    """The filled ``labels.csv`` -> flat metrics: ``episodes``, ``keyworld/object_accuracy`` and
    ``keyworld/<suite>/object_accuracy`` (share of ``yes``). Any row left empty or not yes/no is an error."""
    path = _existing_sheet(labels_csv)
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: not a readable CSV ({' '.join(str(err).split())})") from None
    missing = [c for c in ("episode", "suite", "video", ANSWER) if c not in table.columns]
    if missing:
        raise InputError(f"{path}: column {missing[0]!r} missing (expected {', '.join(COLUMNS)})")
    if table.empty:
        raise InputError(f"{path}: no rows")
    check_rows(table, path, read_export(path))
    correct = [_answer(row[ANSWER], path, i + 2, row) for i, row in table.iterrows()]  # line 1 is the header
    table = table.assign(correct=correct)
    held_out = table[~table["suite"].astype(str).map(is_seen_goal)]  # overall: the held-out suites, as evaluate's
    metrics: Dict[str, float] = {"episodes": int(len(held_out))}
    if len(held_out):
        metrics["keyworld/object_accuracy"] = round(float(held_out["correct"].mean()), 6)
    for suite, part in table.groupby("suite", sort=True):
        metrics[f"keyworld/{suite}/object_accuracy"] = round(float(part["correct"].mean()), 6)
    return metrics


def write_scores(
    labels_csv: str | Path, output: str | Path, rollout_file: str | Path | None = None
) -> Dict[str, float]:
    """:func:`score` (and :func:`check_rollout` when ``rollout_file`` is given), written to ``output`` (JSON,
    atomically) when every check passed; returns the metrics."""
    from kw.io import check_writable, write_json

    if Path(output).resolve() == Path(labels_csv).resolve():
        raise InputError(f"--output={output}: is the labels file itself; name the metrics file to write")
    check_writable(output)  # a folder, FIFO or device is refused before any work
    export_folder = _existing_sheet(labels_csv).resolve().parent
    own = {export_folder / EXPORT, *(export_folder / str(v["video"]) for v in read_export(labels_csv)["videos"])}
    if Path(output).resolve() in own:  # the record and videos the answers are checked against
        raise InputError(
            f"--output={output}: is one of the export's own files; name the metrics file to write "
            "(e.g. metrics/manual_check.json)"
        )
    if rollout_file is not None:
        check_rollout(labels_csv, rollout_file)
    metrics = score(labels_csv)
    write_json(output, metrics)
    return metrics
