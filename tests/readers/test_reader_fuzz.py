"""The seeded fuzz of the raw readers (tests/readers/fuzz_readers.py) at CI size: every mutated LIBERO task file and
LeRobot dataset is read or refused in one line naming the file; no traceback, hang or silent duplicate.
``make fuzz`` runs the same driver with 1,000 cases."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

DRIVER = Path(__file__).with_name("fuzz_readers.py")


@pytest.mark.e2e
def test_mutated_raw_data_is_read_or_refused_in_one_line(tmp_path):
    try:
        proc = subprocess.run(
            [sys.executable, str(DRIVER), "--cases", "40", "--seed", "0"],
            capture_output=True,
            text=True,
            timeout=240,
            cwd=tmp_path,
        )
    except subprocess.TimeoutExpired as err:  # a hang outside the guarded reader: name the case it was in
        cases = [line for line in (err.stderr or b"").decode().splitlines() if line.startswith("case ")]
        pytest.fail(f"the fuzz run hung in {cases[-1] if cases else 'its set-up'}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    assert summary["failures"] == [], json.dumps(summary["failures"], indent=1)
    totals = {o: sum(v.get(o, 0) for v in summary["outcomes"].values()) for o in ("read", "error")}
    assert sum(totals.values()) == 40
    assert totals["error"] >= 8 and totals["read"] >= 8  # the mutations break some reads and not others
    assert {k.split("/")[0] for k in summary["outcomes"]} == {"libero", "lerobot"}


def test_the_fuzz_driver_needs_only_what_make_install_installs(tmp_path):
    """`make fuzz` runs right after `make install`: no pytest or hypothesis (test-install's) may be imported."""
    blocked = (
        "import runpy, sys\n"
        "sys.modules.update(pytest=None, hypothesis=None, selenium=None)  # importing them now fails\n"
        f"sys.argv = [{str(DRIVER)!r}, '--cases', '2', '--seed', '0']\n"
        f"runpy.run_path({str(DRIVER)!r}, run_name='__main__')\n"
    )
    proc = subprocess.run([sys.executable, "-c", blocked], capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout)["failures"] == []
