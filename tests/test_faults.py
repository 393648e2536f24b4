"""Fault points (kw.faults) and the clean-up of what a killed writer leaves (kw.io)."""

import os
import signal
import subprocess
import sys

import pytest

from kw.faults import parse
from kw.io import atomic_path, remove_stale_siblings


def test_parse():
    assert parse("prepare.episode#3") == ("prepare.episode", 3)
    assert parse("io.rename:raw") == ("io.rename:raw", 1)
    for bad in ("", "#2", "x#0", "x#two"):
        with pytest.raises(ValueError, match="KW_KILL_AT"):
            parse(bad)


def _run(point: str, hits: int) -> int:
    code = (
        f"from kw.faults import fault_point\nfor i in range({hits}):\n    fault_point('p')\n    print(i, flush=True)\n"
    )
    env = {**os.environ, "KW_KILL_AT": point}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, start_new_session=True)


def test_the_named_hit_kills_the_process_group():
    killed = _run("p#3", 5)
    assert killed.returncode == -signal.SIGKILL and killed.stdout.split() == ["0", "1"]
    assert _run("q", 5).returncode == 0 and _run("p#9", 5).returncode == 0


def test_a_killed_writers_temporary_siblings_are_removed_on_the_next_write(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    (tmp_path / f"raw.tmp-{dead}").mkdir()
    (tmp_path / f"raw.tmp-{dead}" / "half.hdf5").write_bytes(b"half")
    (tmp_path / f"raw.old-{dead}").write_text("old")
    (tmp_path / f"raw.tmp-{os.getppid()}").mkdir()  # a live process's: left alone
    (tmp_path / "rawer.tmp-1").mkdir()  # another artifact's
    with atomic_path(tmp_path / "raw", is_dir=True) as tmp:
        (tmp / "done").write_text("x")
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["raw", f"raw.tmp-{os.getppid()}", "rawer.tmp-1"])
    assert remove_stale_siblings(tmp_path / "raw") == []


def test_a_zombie_writer_counts_as_gone(tmp_path):
    from kw.io import pid_alive

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    while open(f"/proc/{child.pid}/stat").read().rsplit(")", 1)[1].split()[0] != "Z":
        pass  # exited, not yet reaped: a zombie
    assert not pid_alive(child.pid) and pid_alive(os.getpid())
    (tmp_path / f"raw.tmp-{child.pid}").mkdir()
    assert remove_stale_siblings(tmp_path / "raw") == [tmp_path / f"raw.tmp-{child.pid}"]
    child.wait()
