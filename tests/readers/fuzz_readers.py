"""Seeded fuzzing of the raw readers through ``prepare``: mutated LIBERO task files and LeRobot metadata.

Each case copies a good raw folder, applies one mutation, and runs :func:`kw.data.prepare.prepare_dataset` in this
process (LIBERO files are read in its guarded reader process, with ``prepare.read_timeout_s`` of 5 s). Outcomes:

- ``read``: prepared; then no episode may come out twice (same source and demo) or more often than went in;
- ``error``: a :class:`kw.errors.InputError` (what a stage prints as one line, exit status 2) naming the file;
- ``traceback`` (any other exception), ``duplicate`` (a silent repeat) or ``unnamed`` (an error that does not name
  the file): failures.

A hang outside the guarded reader stops the whole run; the caller's own time limit catches it, and the last
``case <n> <kind>`` line on stderr names the case. ``python tests/readers/fuzz_readers.py --cases N --seed S`` prints
one JSON summary: the count of each outcome per mutation kind, and the failures (``make fuzz`` runs 1,000).
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import sys
import tempfile
import time
import traceback
from collections import Counter, defaultdict
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the data writers

from libero_writer import marked_demo, write_libero  # noqa: E402
from kw.data.config import PrepareConfig  # noqa: E402
from kw.readers.lerobot_keys import LerobotKeys  # noqa: E402
from kw.data.prepare import prepare_dataset  # noqa: E402
from kw.data.prepared_split import PreparedDataset  # noqa: E402
from kw.errors import InputError  # noqa: E402

TASK = "libero_90/T_demo.hdf5"
CFG = dict(height=32, width=32, train_suites=["libero_90"], eval_suites=["libero_10"], read_timeout_s=5.0)
LIBERO_KINDS = ("flip_header", "flip_heap", "flip_any", "link", "shape", "dtype", "attr")
LEROBOT_KINDS = ("info_value", "info_delete", "episodes_line")


# ------------------------------------------------------------------------------------------------ LIBERO
def libero_base(root: Path) -> Path:
    write_libero(root / "raw" / TASK, {"demo_0": marked_demo(100, size=32), "demo_2": marked_demo(90, size=32)})
    write_libero(root / "raw/libero_10/E_demo.hdf5", {"demo_0": marked_demo(90, size=32)}, instruction="stack")
    return root / "raw"


def _flip(path: Path, rng: random.Random, start: int, stop: int) -> str:
    data = bytearray(path.read_bytes())
    at = rng.randrange(max(0, start), max(start + 1, min(stop, len(data) - 8)))
    data[at : at + 8] = bytes(rng.randrange(256) for _ in range(8))
    path.write_bytes(bytes(data))
    return f"8 bytes at {at}"


def _nodes(f: h5py.File, datasets_only: bool = False) -> list:
    names = []
    f.visit(lambda name: names.append(name) if not datasets_only or isinstance(f[name], h5py.Dataset) else None)
    return sorted(names)


def mutate_libero(raw: Path, kind: str, rng: random.Random) -> str:
    """Apply one mutation of ``kind`` to the training task file; returns what was done."""
    path = raw / TASK
    if kind == "flip_header":
        return _flip(path, rng, 0, 2048)
    if kind == "flip_heap":
        heap = path.read_bytes().find(b"GCOL")
        return _flip(path, rng, heap, heap + 256)
    if kind == "flip_any":
        return _flip(path, rng, 0, path.stat().st_size)
    with h5py.File(path, "a") as f:
        if kind == "attr":
            key = rng.choice(["problem_info", "env_args", "bddl_file_name"])
            value = rng.choice([b"\xff\xfe", "{", "[1, 2]", '{"language_instruction": 7}', np.arange(3), ""])
            f["data"].attrs[key] = value
            return f"data.attrs[{key}] = {value!r}"
        name = rng.choice(_nodes(f, datasets_only=kind != "link"))
        if kind == "link":
            del f[name]
            link = rng.choice(
                [h5py.SoftLink("/nowhere"), h5py.ExternalLink("other.h5", "/x"), h5py.SoftLink("/data")]
            )  # the last: a loop back to an ancestor
            f[name] = link
            return f"{name} -> {link}"
        node = f[name]
        shape, dtype = node.shape, node.dtype
        del f[name]
        if kind == "shape":
            new = (
                rng.choice([shape[:-1], shape + (2,), (max(shape[0] // 2, 1),) + shape[1:], (0,) + shape[1:], ()])
                if shape
                else (3,)
            )
            f.create_dataset(name, data=np.zeros(new, dtype))
            return f"{name} shape {shape} -> {new}"
        new_dtype = rng.choice(["str", np.int8, np.float16, np.bool_, np.complex64, np.uint16])
        if new_dtype == "str":
            f.create_dataset(name, data=np.full(shape, "x", dtype=object), dtype=h5py.string_dtype())
        else:
            f.create_dataset(name, data=np.zeros(shape, dtype=new_dtype))
        return f"{name} dtype {dtype} -> {new_dtype}"


# ----------------------------------------------------------------------------------------------- LeRobot
def lerobot_base(root: Path) -> Path:
    from lerobot_writer import write_v21_images

    libero = libero_base(root / "libero")
    for suite in ("libero_90", "libero_10"):
        write_v21_images(libero, suite, root / "raw" / suite)
    return root / "raw"


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _set(obj, path, value=None, delete=False):
    for key in path[:-1]:
        obj = obj[key]
    if delete:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value


VALUES = [None, "x", -1, 0, 10**12, 2.5, [], {}, True, "{episode_idx}", "../../../outside.parquet", [1, "a"]]


def mutate_lerobot(raw: Path, kind: str, rng: random.Random) -> str:
    meta = raw / "libero_90" / "meta"
    if kind in ("info_value", "info_delete"):
        info = json.loads((meta / "info.json").read_text())
        path = rng.choice([p for p in _paths(info) if p])
        if kind == "info_delete":
            _set(info, path, delete=True)
            done = f"info.json: deleted {'/'.join(map(str, path))}"
        else:
            value = rng.choice(VALUES)
            _set(info, path, value)
            done = f"info.json: {'/'.join(map(str, path))} = {value!r}"
        (meta / "info.json").write_text(json.dumps(info))
        return done
    lines = (meta / "episodes.jsonl").read_text().splitlines()
    i = rng.randrange(len(lines))
    row = json.loads(lines[i])
    how = rng.choice(["duplicate", "drop_key", "value", "garbage", "truncate"])
    if how == "duplicate":
        lines.insert(i, lines[i])
    elif how == "drop_key":
        row.pop(rng.choice(sorted(row)))
        lines[i] = json.dumps(row)
    elif how == "value":
        key = rng.choice(sorted(row))
        row[key] = rng.choice(VALUES)
        lines[i] = json.dumps(row)
    elif how == "garbage":
        lines[i] = lines[i][: len(lines[i]) // 2]
    else:
        lines = lines[:i]
    (meta / "episodes.jsonl").write_text("\n".join(lines) + ("\n" if lines else ""))
    return f"episodes.jsonl line {i + 1}: {how}"


# ------------------------------------------------------------------------------------------------ driver
def run_case(raw: Path, out: Path, source: str, skip: bool) -> tuple:
    """``(outcome, detail)`` of one prepare over ``raw``, with ``on_bad_episode=skip`` or ``raise``."""
    cfg = PrepareConfig(**CFG, on_bad_episode="skip" if skip else "raise")
    try:
        prepare_dataset(raw, out, cfg, raw_format=source, lerobot=LerobotKeys() if source == "lerobot" else None)
    except InputError as err:
        named = str(raw) in str(err) or "prepare." in str(err)
        return ("error" if named else "unnamed"), str(err)
    except Exception:  # noqa: BLE001 (the failure under test)
        return "traceback", traceback.format_exc(limit=4)
    seen = Counter()
    for split in ("train", "eval"):
        with PreparedDataset(out / f"{split}.h5") as ds:
            seen.update(zip(ds.column("source"), ds.column("demo")))
    twice = [key for key, n in seen.items() if n > 1]
    return ("duplicate", str(twice)) if twice else ("read", f"{sum(seen.values())} episodes")


def fuzz(cases: int, seed: int, work: Path) -> dict:
    bases = {"libero": libero_base(work / "base_libero"), "lerobot": lerobot_base(work / "base_lerobot")}
    rng = random.Random(seed)
    counts = defaultdict(Counter)
    failures = []
    slowest = 0.0
    for n in range(cases):
        source = "lerobot" if n % 4 == 3 else "libero"
        kind = rng.choice(LEROBOT_KINDS if source == "lerobot" else LIBERO_KINDS)
        case = work / f"case_{n}"
        shutil.copytree(bases[source], case / "raw")
        done = (mutate_lerobot if source == "lerobot" else mutate_libero)(
            case / "raw", kind, random.Random(rng.random())
        )
        print(f"case {n} {source}/{kind}: {done}", file=sys.stderr, flush=True)
        start = time.monotonic()
        outcome, detail = run_case(case / "raw", case / "out", source, skip=rng.random() < 0.3)
        slowest = max(slowest, time.monotonic() - start)
        counts[f"{source}/{kind}"][outcome] += 1
        if outcome not in ("read", "error"):
            failures.append({"case": n, "mutation": f"{source}/{kind}: {done}", "outcome": outcome, "detail": detail})
        shutil.rmtree(case)
    return {
        "cases": cases,
        "seed": seed,
        "outcomes": {k: dict(v) for k, v in sorted(counts.items())},
        "failures": failures,
        "slowest_case_s": round(slowest, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    import logging
    import os

    logging.disable(logging.WARNING)  # skipped episodes are expected here
    os.environ["TQDM_DISABLE"] = "1"  # one line per case on stderr
    with tempfile.TemporaryDirectory(prefix="kw-fuzz-") as work:
        print(json.dumps(fuzz(args.cases, args.seed, Path(work)), indent=1))


if __name__ == "__main__":
    main()
