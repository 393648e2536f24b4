"""The queue driver of ``make paper`` against a stand-in ``dvc`` (a shell script): how it reads ``dvc queue status``
and how it says what went wrong. The real queue runs in ``tests/e2e/test_pipeline.py``."""

import os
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
    assert tasks == {
        ("1a2b3c4", "keyworld-10"): "Success",
        ("5d6e7f8", "uniform-20"): "Running",
        ("9a8b7c6", "keyworld-40"): "Failed",
        ("0f1e2d3", ""): "Queued",
    }  # an unnamed one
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


def _git(repo, *args):
    import subprocess

    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args],
        cwd=repo,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()


def test_the_report_shows_only_variants_that_ran_keyworld_20s_pipeline_and_names_the_rest(tmp_path):
    from kw.report.paper_runs import comparable_runs

    _git(tmp_path, "init", "-q")
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "model.py").write_text("width = 128\n")
    (tmp_path / "src" / "report.py").write_text("title = 'a'\n")  # no stage depends on it
    (tmp_path / "dvc.yaml").write_text(
        "stages:\n  train:\n    cmd: python src/model.py\n    deps:\n      - src/model.py\n      - ${item}\n"
    )
    (tmp_path / "params.yaml").write_text("lr: 1\n")
    _git(tmp_path, "add", "-A")
    _git(tmp_path, "commit", "-qm", "first")
    first = _git(tmp_path, "rev-parse", "HEAD")
    (tmp_path / "src" / "report.py").write_text("title = 'b'\n")  # outside the pipeline: still comparable
    _git(tmp_path, "commit", "-qam", "report")
    report = _git(tmp_path, "rev-parse", "HEAD")
    (tmp_path / "src" / "model.py").write_text("width = 256\n")
    _git(tmp_path, "commit", "-qam", "model")
    model = _git(tmp_path, "rev-parse", "HEAD")

    def runs(**baselines):
        return {name.replace("_", "-"): {"baseline": b} for name, b in baselines.items()}

    shown, said = comparable_runs(tmp_path, runs(keyworld_20=first, frame_to_frame=first))
    assert list(shown) == ["keyworld-20", "frame-to-frame"] and said == [
        f"The variants shown ran from commit `{first[:7]}`."
    ]
    shown, said = comparable_runs(
        tmp_path, runs(keyworld_20=first, frame_to_frame=report, uniform_20=model, keyworld_10=None)
    )
    assert list(shown) == ["keyworld-20", "frame-to-frame"]
    assert said[0].startswith(f"The variants shown ran from commits `{first[:7]}`, `{report[:7]}`, with the same")
    assert "**Left out: keyworld-10**, which ran before commits were recorded" in said[1]
    assert "`kw paper --only keyworld-10`" in said[1]
    assert said[2].startswith("**Left out: uniform-20**, whose pipeline differs from keyworld-20's in src/model.py")
    shown, said = comparable_runs(tmp_path, runs(frame_to_frame=None))  # nothing recorded: shown as it is
    assert list(shown) == ["frame-to-frame"] and said == ["No variant recorded the commit it ran from."]


def test_a_variants_times_are_labelled_with_the_machine_and_kernels_that_made_them(tmp_path):
    from kw.report.paper_runs import machine, timed_on

    assert (
        timed_on({"machine": "x86_64, AMD EPYC, 2 cores", "device": "CPU", "cpu_kernels": "AVX2"})
        == "x86_64, AMD EPYC, 2 cores, CPU (AVX2 kernels)"
    )
    assert (
        timed_on({"machine": "x86_64, AMD EPYC, 16 cores", "device": "NVIDIA H100", "cpu_kernels": "AVX2"})
        == "x86_64, AMD EPYC, 16 cores, NVIDIA H100"
    )
    (tmp_path / "params.yaml").write_text("profile: tiny\n")
    here = machine(tmp_path)
    assert here["profile"] == "tiny" and here["machine"].endswith(f"{os.cpu_count()} cores")
    assert here["cpu_kernels"] in ("DEFAULT", "AVX2", "AVX512", "ZVECTOR", "SVE256", "SVE")
