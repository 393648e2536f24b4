"""The queue driver of ``make paper`` against a stand-in ``dvc`` (a shell script): how it reads ``dvc queue status``
and how it says what went wrong. The real queue runs in ``tests/e2e/test_pipeline.py``."""

import stat

import pytest

from kw.errors import InputError
from kw.report.paper_runs import Variant, queue_status, run_variants

STATUS = """Task     Name           Created    Status
1a2b3c4  keyworld-10    07:50 PM   Success
5d6e7f8  uniform-20     07:51 PM   Running
9a8b7c6  keyworld-40    Dec 17, 2026   Failed
0f1e2d3                 07:52 PM   Queued

Worker status: 1 active, 1 idle
"""


def fake_dvc(tmp_path, body: str):
    path = tmp_path / "dvc"
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IEXEC)
    return str(path)


def test_queue_status_reads_every_task_and_the_workers(tmp_path):
    (tmp_path / "status.txt").write_text(STATUS)
    dvc = fake_dvc(tmp_path, f'cat "{tmp_path}/status.txt"\n')
    tasks, workers = queue_status(tmp_path, dvc, {"PATH": "/usr/bin:/bin"})
    assert tasks == {("1a2b3c4", "keyworld-10"): "Success", ("5d6e7f8", "uniform-20"): "Running",
                     ("9a8b7c6", "keyworld-40"): "Failed", ("0f1e2d3", ""): "Queued"}  # an unnamed one
    assert workers == 2
    (tmp_path / "status.txt").write_text("No experiment tasks in the queue.\n")
    assert queue_status(tmp_path, dvc, {"PATH": "/usr/bin:/bin"}) == ({}, None)


def test_a_variant_that_cannot_be_queued_is_named_in_one_line(tmp_path):
    dvc = fake_dvc(tmp_path, 'if [ "$2" = "run" ]; then echo "ERROR: unknown key rollout.nope" >&2; exit 1; fi\n')
    with pytest.raises(InputError, match=r"variant bad \(rollout.nope=1\) could not be queued: ERROR: unknown key"):
        run_variants(tmp_path, [Variant("bad", ("rollout.nope=1",))], dvc=dvc)


def test_jobs_must_be_at_least_one(tmp_path):
    with pytest.raises(InputError, match="--jobs=0"):
        run_variants(tmp_path, [Variant("k", ())], dvc="dvc", jobs=0)
