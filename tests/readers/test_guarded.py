"""kw.readers.guarded: calls in a reader process that end, one way or another, within their limit."""

from __future__ import annotations

import math
import os
import pickle
import time

import pytest

from kw.readers.guarded import GuardedWorker, ReadAborted, cached, forget
from kw.readers.libero import LiberoFormatError, task_file_contents


def test_a_call_past_its_limit_is_stopped_and_the_next_call_gets_a_fresh_reader():
    with GuardedWorker(timeout_s=1) as worker:
        assert worker.call(math.sqrt, 16.0) == 4.0
        start = time.monotonic()
        with pytest.raises(ReadAborted, match=r"did not finish within 1 s"):
            worker.call(time.sleep, 3600)
        assert time.monotonic() - start < 10
        assert not worker.running
        assert worker.call(math.sqrt, 9.0) == 3.0


def test_a_reader_that_dies_is_an_error_not_a_crash_of_the_caller():
    with GuardedWorker(timeout_s=30) as worker:
        with pytest.raises(ReadAborted, match=r"the reader process died \(signal 6\)"):
            worker.call(os.abort)
        assert worker.call(math.sqrt, 4.0) == 2.0


SCRIPT = """import math
from kw.readers.guarded import GuardedWorker

def main():
    with GuardedWorker(timeout_s=60) as worker:
        print(worker.call(math.sqrt, 16.0))
%s
"""


@pytest.mark.parametrize("guarded", [True, False], ids=["with a main guard", "without"])
def test_a_script_without_a_main_guard_is_told_so(guarded, tmp_path):
    import subprocess
    import sys

    top = 'if __name__ == "__main__":\n    main()' if guarded else "main()"
    (tmp_path / "script.py").write_text(SCRIPT % top)
    done = subprocess.run([sys.executable, "script.py"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    if guarded:
        assert done.returncode == 0 and done.stdout.strip() == "4.0", done.stderr
        return
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("kw.readers.guarded.ReaderNotStarted: the reader process could not start"), last
    assert 'without `if __name__ == "__main__":`' in last
    assert "can only join" not in done.stderr and "corrupt" not in done.stderr


def test_errors_come_back_as_raised(tmp_path):
    with GuardedWorker(timeout_s=30) as worker:
        with pytest.raises(ValueError, match="invalid literal"):
            worker.call(int, "x")
        with pytest.raises(LiberoFormatError) as info:  # rebuilt from its parts on this side
            worker.call(task_file_contents, tmp_path / "missing_demo.hdf5")
    assert str(info.value).startswith(f"{tmp_path / 'missing_demo.hdf5'}: not a readable HDF5 file")
    assert info.value.file == str(tmp_path / "missing_demo.hdf5") and info.value.demo is None
    error = LiberoFormatError("f.hdf5", "demo_3", "actions", "missing")
    assert str(pickle.loads(pickle.dumps(error))) == "f.hdf5: demo_3/actions: missing"


def test_a_reader_is_cleaned_up_when_its_caller_is_done():
    with GuardedWorker(timeout_s=30) as worker:
        pid = worker.call(os.getpid)
    assert not worker.running
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_the_cache_closes_what_it_made():
    closed = []

    class Handle:
        def close(self):
            closed.append(self)

    first = cached("k", Handle)
    assert cached("k", Handle) is first
    forget("k")
    assert closed == [first] and cached("k", Handle) is not first
    forget()
    assert len(closed) == 2
