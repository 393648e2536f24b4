"""The prepare stage's logic: LIBERO task files (or LeRobot datasets) -> fixed-length, upright, resized episodes
per split.

Per demo, in order: validate (``kw.readers.libero``), drop no-op steps, drop the episode if fewer than
``min_steps`` steps remain, pick ``frames`` instants spread uniformly over the kept steps, turn those images
upright and resize them, and sample every robot state at the same instants. The clip's rate is recorded as
``fps`` (16 Hz in the paper). Suites listed in ``train_suites`` go to ``train.h5``, ``eval_suites`` to ``eval.h5``;
with ``heldin_demos`` the first demos of each training task go to ``eval.h5`` instead, after the held-out suites, as
suite ``<suite>_heldin`` (``kw.data.prepared_split.HELDIN_SUFFIX``), and with ``validation_demos`` the next ones
as the validation split ``<suite>_val``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import Counter
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np
from tqdm import tqdm

from kw.config import as_dict
from kw.data.cameras import upright
from kw.data.config import PrepareConfig
from kw.data.episodes import noop_keep_mask, resample_indices, resize_frames
from kw.data.prepared_split import (
    HELDIN_SUFFIX,
    SPLITS,
    VALIDATION_SUFFIX,
    PreparedDataset,
    PreparedEpisode,
    PreparedWriter,
)
from kw.errors import InputError
from kw.faults import fault_point
from kw.io import atomic_path, write_json
from kw.readers.guarded import GuardedWorker, ReadAborted
from kw.readers.lerobot import INFO, LerobotDataset, LerobotFormatError, read_info
from kw.readers.lerobot import check_root as lerobot_check_root
from kw.readers.lerobot import state_widths as lerobot_state_widths
from kw.readers.lerobot_keys import LerobotKeys
from kw.readers.libero import (
    STATE_KEYS,
    LiberoFormatError,
    RawEpisode,
    RawFormatError,
    check_root,
    close_task_file,
    iter_suites,
    read_task_episode,
    task_file_contents,
)

log = logging.getLogger(__name__)
# How prepare runs, not what it writes: left out of meta.json, which stays a function of the inputs alone.
RUN_ONLY_PARAMS = ("read_timeout_s",)
EpisodeReader = Callable[..., RawEpisode]  # reader(select_frames=...) -> one validated raw episode


def frame_steps(actions: np.ndarray, cfg: PrepareConfig) -> np.ndarray:
    """The raw steps that become the ``cfg.frames`` frames: uniformly spread over the steps kept after
    no-op removal. Empty when fewer than ``cfg.min_steps`` steps are kept (the episode is dropped).

    Args:
        actions: ``(T, 7)``. Returns: ``(cfg.frames,)`` or ``(0,)`` int64, increasing.
    """
    return _kept_and_frame_steps(actions, cfg)[1]


def _kept_and_frame_steps(actions: np.ndarray, cfg: PrepareConfig):
    kept = noop_keep_mask(actions, cfg.noop_threshold).nonzero()[0]
    if len(kept) < cfg.min_steps:
        return len(kept), np.zeros(0, dtype=np.int64)
    return len(kept), kept[resample_indices(len(kept), cfg.frames)]


def prepare_episode(ep: RawEpisode, cfg: PrepareConfig, source: str) -> Optional[PreparedEpisode]:
    """One raw demo (read with ``select_frames=frame_steps``) -> a prepared episode, or None when too short."""
    kept, steps = _kept_and_frame_steps(ep.actions, cfg)
    if len(steps) == 0:
        return None
    frames = ep.frames[np.searchsorted(ep.frame_steps, steps)]
    frames = resize_frames(upright(frames, cfg.flip), cfg.height, cfg.width)
    return PreparedEpisode(
        frames=frames,
        states={n: a[steps] for n, a in ep.states.items()},
        steps=steps,
        instruction=ep.instruction,
        suite=ep.suite,
        task=ep.task,
        source=source,
        demo=ep.demo,
        raw_steps=ep.num_steps,
        kept_steps=int(kept),
    )


def _guarded(worker: GuardedWorker, path: Path, demo: Optional[str], fn: Callable, *args, **kwargs):
    """``fn`` in the reader process; a read that hangs or kills it is an error about the whole file (its other
    demos would likely hang too), raised or, with ``on_bad_episode=skip``, skipped as a bad file."""
    try:
        return worker.call(fn, *args, **kwargs)
    except ReadAborted as err:
        raise LiberoFormatError(path, None, None, f"{demo}: {err.problem}" if demo else err.problem) from None


@contextmanager
def _libero_file(
    path: Path, suite: str, cfg: PrepareConfig, worker: GuardedWorker
) -> Iterator[List[Tuple[str, EpisodeReader]]]:
    """The demos of one LIBERO task file, each with its reader; the file is read in ``worker`` (a user's file
    may be corrupt in ways that hang libhdf5) and stays open there inside the ``with``."""
    instruction, demos = _guarded(worker, path, None, task_file_contents, path)
    if not demos:
        raise LiberoFormatError(path, None, "data", "no demo_<i> groups (an empty task file)")
    try:
        yield [
            (demo, partial(_guarded, worker, path, demo, read_task_episode, path, suite, demo, instruction, cfg.camera))
            for demo in demos
        ]
    finally:
        if worker.running:  # not after an aborted read: that process is gone, and the file with it
            _guarded(worker, path, None, close_task_file, path)


@contextmanager
def _lerobot_dataset(
    folder: Path, suite: str, cfg: PrepareConfig, keys: LerobotKeys
) -> Iterator[List[Tuple[str, EpisodeReader]]]:
    """The episodes of one suite's LeRobot dataset, each with its reader."""
    ds = LerobotDataset(folder)
    if not ds.episodes:
        raise LerobotFormatError(folder, None, None, "no episodes")
    yield [
        (f"episode_{e.index}", partial(ds.read_episode, e, suite, keys.cameras, cfg.camera, keys.states, keys.action))
        for e in ds.episodes
    ]


def _units(
    raw_dir: Path, suites: Sequence[str], cfg: PrepareConfig, raw_format: str, keys: LerobotKeys, worker: GuardedWorker
):
    """``(suite, unit path, open)``: LIBERO task files, or one LeRobot dataset per suite; ``open()`` is a context
    manager giving the unit's ``(demo, reader)`` pairs (a format error there concerns the whole unit)."""
    if raw_format == "lerobot":
        for suite in suites:
            yield suite, raw_dir / suite, partial(_lerobot_dataset, raw_dir / suite, suite, cfg, keys)
    else:
        for suite, path in iter_suites(raw_dir, suites):
            yield suite, path, partial(_libero_file, path, suite, cfg, worker)


def state_widths(raw_dir: Path, suites: Sequence[str], raw_format: str, keys: LerobotKeys) -> Dict[str, int]:
    """The prepared split's state names and widths: LIBERO's schema, or the LeRobot mapping's columns."""
    if raw_format == "lerobot":  # from the first dataset's info.json (each episode is checked against it)
        return lerobot_state_widths(read_info(raw_dir / suites[0]), keys.states, raw_dir / suites[0] / INFO)
    return {n: w for n, (_, w) in STATE_KEYS.items()}


def _prepare_split(
    raw_dir: Path,
    suites: Sequence[str],
    out_file: Path,
    cfg: PrepareConfig,
    counts: Counter,
    per_suite: Dict[str, Counter],
    short: Dict[str, str],
    raw_format: str,
    keys: LerobotKeys,
    heldin: Optional[PreparedWriter] = None,
    append: Optional[Path] = None,
) -> int:
    """One split file. ``heldin``: where the first ``cfg.heldin_demos`` episodes of each task go instead (the
    training split); ``append``: a prepared file whose episodes are copied in after the suites' (the eval split)."""
    if suites:
        dims = state_widths(raw_dir, suites, raw_format, keys)
    else:  # an eval split of held-in episodes alone
        with PreparedDataset(append) as extra:
            dims = {n: v.shape[1] for n, v in extra[0].states.items()}
    taken: Counter = Counter()  # held-in episodes per task so far
    with (
        PreparedWriter(out_file, cfg.frames, cfg.height, cfg.width, dims, cfg.fps, cfg.compression) as writer,
        GuardedWorker(cfg.read_timeout_s) as worker,
        tqdm(
            list(_units(raw_dir, suites, cfg, raw_format, keys, worker)),
            desc=f"prepare {out_file.stem}",
            unit="file",
            leave=False,
        ) as bar,
    ):
        for suite, unit, open_unit in bar:
            try:
                with open_unit() as demos:
                    for demo, read in demos:
                        counts["episodes_in"] += 1
                        per_suite[suite]["episodes_in"] += 1
                        try:
                            raw = read(select_frames=partial(frame_steps, cfg=cfg))
                            widths = {n: a.shape[1] for n, a in raw.states.items()}
                            if widths != dims:
                                raise RawFormatError(
                                    unit, demo, None, f"state widths {widths}, but the split's first dataset has {dims}"
                                )
                        except RawFormatError as err:
                            if cfg.on_bad_episode == "raise" or err.demo is None:  # None: the whole file is bad
                                raise
                            log.warning("skipping bad episode: %s", err)
                            counts["dropped_bad_episode"] += 1
                            continue
                        source = Path(raw.source).relative_to(raw_dir).as_posix()
                        ep = prepare_episode(raw, cfg, source)
                        if ep is None:
                            counts["dropped_too_short"] += 1
                            log.info(
                                "dropping %s %s: %d steps after no-op removal (< min_steps %d)",
                                source,
                                demo,
                                int(noop_keep_mask(raw.actions, cfg.noop_threshold).sum()),
                                cfg.min_steps,
                            )
                            short.setdefault("first", f"{source} {demo} ({raw.num_steps} steps)")
                            continue
                        if heldin is not None and taken[ep.task] < cfg.heldin_demos + cfg.validation_demos:
                            role = "heldin" if taken[ep.task] < cfg.heldin_demos else "validation"
                            taken[ep.task] += 1
                            suffix = HELDIN_SUFFIX if role == "heldin" else VALIDATION_SUFFIX
                            heldin.append(dataclasses.replace(ep, suite=suite + suffix))
                            per_suite[suite][f"{role}_out"] += 1
                        else:
                            writer.append(ep)
                        fault_point("prepare.episode")
                        counts["episodes_out"] += 1
                        per_suite[suite]["episodes_out"] += 1
            except RawFormatError as err:
                if cfg.on_bad_episode == "raise" or err.demo is not None:
                    raise
                log.warning("skipping bad file: %s", err)
                counts["dropped_bad_file"] += 1
        if append is not None:
            with PreparedDataset(append) as extra:
                for i in range(len(extra)):
                    writer.append(extra[i])
    log.info("%s: %d episodes", out_file.name, writer.count)
    return writer.count


@contextmanager
def _heldin_writer(path: Optional[Path], cfg: PrepareConfig, dims: Dict[str, int]):
    """A writer for the held-in episodes at ``path``, or None when there is none to write."""
    if path is None:
        yield None
        return
    with PreparedWriter(path, cfg.frames, cfg.height, cfg.width, dims, cfg.fps, cfg.compression) as writer:
        yield writer


def prepare_dataset(
    raw_dir: str | Path,
    out_dir: str | Path,
    cfg: PrepareConfig,
    raw_format: str = "libero",
    lerobot: Optional[LerobotKeys] = None,
) -> dict:
    """Write ``out_dir/{train,eval}.h5`` and ``out_dir/meta.json`` atomically; return the meta dict.

    ``raw_format`` is ``libero`` (task files, :mod:`kw.readers.libero`) or ``lerobot`` (one LeRobot dataset per suite,
    :mod:`kw.readers.lerobot`, its columns mapped by ``lerobot``).

    ``meta.json`` holds only what is a function of the inputs (params, counts), so the artifact is
    reproducible byte for byte; the throughput is returned under ``timing`` for the caller to report.
    """
    raw_dir, out_dir = Path(raw_dir), Path(out_dir)
    start = time.perf_counter()
    counts: Counter = Counter(
        episodes_in=0, episodes_out=0, dropped_too_short=0, dropped_bad_episode=0, dropped_bad_file=0
    )
    per_suite: Dict[str, Counter] = {
        s: Counter(episodes_in=0, episodes_out=0) for s in list(cfg.train_suites) + list(cfg.eval_suites)
    }
    splits = dict(zip(SPLITS, (cfg.train_suites, cfg.eval_suites)))
    keys = lerobot or LerobotKeys()
    if raw_format == "lerobot" and cfg.flip == "rot180":
        log.warning(
            "data.source=lerobot with prepare.flip=rot180: LeRobot's LIBERO conversions store images "
            "upright; set prepare.flip=none unless yours kept LIBERO's upside-down images"
        )
    check = lerobot_check_root if raw_format == "lerobot" else check_root
    check(raw_dir, {f"prepare.{split}_suites": suites for split, suites in splits.items()})
    short: Dict[str, str] = {}  # the first episode dropped as too short, for the error message
    with atomic_path(out_dir, is_dir=True) as tmp:
        heldin_file = tmp / "heldin.h5"  # the training tasks' held-in episodes, until eval.h5 takes them
        held_back = cfg.heldin_demos + cfg.validation_demos  # per training task, kept out of train.h5
        for split, suites in splits.items():
            if not suites and not (split == "eval" and held_back):
                continue
            short.clear()
            with _heldin_writer(
                heldin_file if split == "train" and held_back else None,
                cfg,
                state_widths(raw_dir, suites, raw_format, keys) if suites else {},
            ) as heldin:
                written = _prepare_split(
                    raw_dir,
                    suites,
                    tmp / f"{split}.h5",
                    cfg,
                    counts,
                    per_suite,
                    short,
                    raw_format,
                    keys,
                    heldin,
                    heldin_file if split == "eval" and held_back else None,
                )
            if written > 0:
                continue
            example = (
                f"; too short (< prepare.min_steps={cfg.min_steps} steps without no-ops): e.g. {short['first']}"
                if short
                else ""
            )
            held = sum(c["heldin_out"] + c["validation_out"] for c in per_suite.values())
            if split == "train" and held:
                example += (
                    f"; prepare.heldin_demos={cfg.heldin_demos} and validation_demos={cfg.validation_demos} "
                    f"held back all {held} (lower them)"
                )
            raise InputError(
                f"{raw_dir}: no {split} episode ({', '.join(suites)}) survived preparation ({dict(counts)}){example}"
            )
        heldin_file.unlink(missing_ok=True)
        params = {k: v for k, v in as_dict(cfg).items() if k not in RUN_ONLY_PARAMS}
        params = params if raw_format == "libero" else {**params, "lerobot": as_dict(keys)}
        meta = {
            "stage": "prepare",
            "params": params,
            "counts": dict(counts),
            "suites": {s: dict(c) for s, c in per_suite.items()},
            "splits": {k: list(v) for k, v in splits.items()},
        }
        write_json(tmp / "meta.json", meta)
    seconds = time.perf_counter() - start
    return {**meta, "timing": {"seconds": seconds, "episodes_in_per_s": counts["episodes_in"] / max(seconds, 1e-9)}}
