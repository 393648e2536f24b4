"""A write that finds no room, in the stages that write the most: `prepare` (HDF5 through libhdf5, which once
crashed the process with SIGSEGV at exit) and a training checkpoint (torch.save's zip writer, whose short write
carries no errno). A file-size limit (`ulimit -f`) gives the same failed write as a full disk without a small file
system. Each ends in one line with exit status 2, leaves nothing half-written, and a rerun with room recovers."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from kw.errors import disk_full, no_room
from kw.tools.params import compose_params
from conftest import REPO
from libero_writer import marked_demo, write_libero


def _limit(kib: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (kib * 1024, kib * 1024))

    return apply


def _stage(name: str, args, cwd: Path, kib: int | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    return subprocess.run(
        [sys.executable, str(REPO / "stages" / f"{name}.py"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=_limit(kib) if kib else None,
    )


def _smoke_params(folder: Path, **prepare) -> None:
    params = yaml.safe_load(compose_params(["profile=smoke"], REPO / "conf"))
    params["prepare"].update(height=64, width=64, eval_suites=["libero_10"], **prepare)
    (folder / "params.yaml").write_text(yaml.safe_dump(params))


def _error_line(done: subprocess.CompletedProcess, stage: str) -> str:
    assert done.returncode == 2, done.stderr[-3000:]
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
    errors = [line for line in done.stderr.splitlines() if line.startswith(f"{stage}: error: ")]
    assert len(errors) == 1, done.stderr[-3000:]
    return errors[0]


def test_prepare_with_no_room_ends_in_one_line_and_a_rerun_recovers(tmp_path):
    _smoke_params(tmp_path)
    for i in range(3):
        write_libero(tmp_path / f"raw/libero_90/T{i}_demo.hdf5", {f"demo_{d}": marked_demo(100) for d in range(3)})
    write_libero(tmp_path / "raw/libero_10/E_demo.hdf5", {"demo_0": marked_demo(100)})
    line = _error_line(_stage("prepare", ["raw", "prepared", "m.json"], tmp_path, kib=100), "prepare")
    assert line == (
        "prepare: error: prepared: not written, the file-size limit is reached (ulimit -f) (File too "
        "large); nothing half-written was kept: free space and rerun"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml", "raw"]  # no temporary folder left
    again = _stage("prepare", ["raw", "prepared", "m.json"], tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert sorted(p.name for p in (tmp_path / "prepared").iterdir()) == ["eval.h5", "meta.json", "train.h5"]


def test_a_checkpoint_with_no_room_ends_in_one_line_and_keeps_nothing_half_written(keyframed, tmp_path):
    _smoke_params(tmp_path)
    args = [str(keyframed["prepared"]), str(keyframed["keyframes"]), "gap", "ck", "live"]
    line = _error_line(_stage("train_gap", args, tmp_path, kib=50), "train_gap")
    assert line == (
        "train_gap: error: ck/step_3: not written, the file-size limit is reached (ulimit -f) (File too "
        "large); nothing half-written was kept: free space and rerun"
    )
    assert not (tmp_path / "gap").exists() and list((tmp_path / "ck").iterdir()) == []
    again = _stage("train_gap", args, tmp_path)
    assert again.returncode == 0, again.stderr[-3000:]
    assert (tmp_path / "gap" / "model.safetensors").is_file()


@pytest.mark.parametrize(
    "message, code",
    [
        (
            "Can't decrement id ref count (file write failed: time = Thu Dec 24 2026\n, filename = 'p.tmp-1/train.h5', "
            "file descriptor = 4, errno = 28, error message = 'No space left on device', buf = 0x5, "
            "total write size = 9)",
            28,
        ),
        (
            "Can't decrement id ref count (file write failed: ..., filename = 'a.h5', errno = 5, "
            "error message = 'I/O')",
            None,
        ),  # an I/O error is not a lack of room: it keeps its traceback
        ("[enforce fail at inline_container.cc:672] . unexpected pos 50240 vs 50128", 28),  # no ulimit -f here
        ("shape mismatch", None),
    ],
)
def test_no_room_is_read_from_libhdf5_and_torch_messages(message, code):
    assert no_room(RuntimeError(message)) == code


def test_a_short_write_without_a_file_name_is_still_one_line():
    """torch.save's short write names no file: the line says what happened without one (it raised AttributeError)."""
    line = disk_full(RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 50240 vs 50128"))
    assert line == (
        "not written, the disk is full (No space left on device); nothing half-written was kept: free space and rerun"
    )
