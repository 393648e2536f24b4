"""`make paper` and DVC's queue after a kill: a task that a killed worker left "Running" ends the wait with one
line naming it and how to clear it, and a rerun clears it first. DVC is stood in for by a script that prints
`dvc queue status` as DVC 3 does and keeps the queue in a JSON file (a real worker kill is timing-dependent)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from kw.report.paper_runs import ORPHANED, Variant, clear_orphans, orphaned_tasks, run_variants, wait_for

FAKE_DVC = r"""#!{python}
import json, sys
from pathlib import Path
state_file = Path(__file__).with_name("queue.json")
state = json.loads(state_file.read_text())
args = sys.argv[1:]
state["calls"].append(" ".join(args))
if args[:2] == ["queue", "status"]:
    if state.get("succeed_after") is not None and state["calls"].count("queue status") > state["succeed_after"]:
        state["tasks"] = [[t, n, "Success" if s == "Running" else s] for t, n, s in state["tasks"]]
    print("Task     Name            Created    Status")
    for task, name, status in state["tasks"]:
        print(f"{task:<8} {name:<15} 01:02 PM   {status}")
    print("")
    print(f"Worker status: {state['workers']} active, 0 idle")
elif args[:2] == ["queue", "kill"]:
    state["tasks"] = [[t, n, "Failed" if n == args[2] and s == "Running" else s] for t, n, s in state["tasks"]]
elif args[:3] == ["exp", "run", "--queue"]:
    state["tasks"].append([f"{len(state['tasks']):07x}", args[args.index("-n") + 1], "Queued"])
elif args[:2] == ["queue", "start"]:  # a worker takes the task and is killed: "Running", no worker left
    state["tasks"] = [[t, n, "Running" if s == "Queued" else s] for t, n, s in state["tasks"]]
    state["workers"] = 0
elif args[:2] == ["queue", "logs"]:
    print("Running stage 'simulate':")
state_file.write_text(json.dumps(state))
"""


def _fake_dvc(tmp_path, tasks=(), workers=0):
    dvc = tmp_path / "bin" / "dvc"
    dvc.parent.mkdir()
    dvc.write_text(FAKE_DVC.replace("{python}", sys.executable))
    dvc.chmod(0o755)
    (tmp_path / "bin" / "queue.json").write_text(
        json.dumps({"tasks": [list(t) for t in tasks], "workers": workers, "calls": []})
    )
    (tmp_path / "repo").mkdir()
    (tmp_path / "repo" / "params.yaml").write_text("profile: smoke\n")  # the machine record reads the profile
    return str(dvc)


def _state(tmp_path):
    return json.loads((tmp_path / "bin" / "queue.json").read_text())


def test_a_task_left_running_by_a_killed_worker_ends_the_wait_with_one_line(tmp_path, capsys):
    dvc = _fake_dvc(tmp_path)
    failed = run_variants(tmp_path / "repo", [Variant("keyworld-20", ("keyframe_ratio=0.2",))], dvc=dvc, poll_s=0.01)
    assert failed == ["keyworld-20"]
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "make paper: variant keyworld-20: its queue task is 'Running' but no live worker runs it (its "
        "worker was killed); clear it with `dvc queue kill keyworld-20` (or `dvc exp remove keyworld-20`), "
        "or rerun it with `kw paper --only keyworld-20`, which clears it first"
    ]
    assert not (tmp_path / "repo" / "reports" / "paper" / "runs" / "keyworld-20").exists()  # nothing collected
    # the rerun: the orphan is marked failed before the variant is queued again
    assert clear_orphans(tmp_path / "repo", ["keyworld-20", "keyworld-10"], dvc, dict(os.environ)) == ["keyworld-20"]
    assert _state(tmp_path)["tasks"] == [["0000000", "keyworld-20", "Failed"]]
    assert "queue kill keyworld-20" in _state(tmp_path)["calls"]


def test_a_running_task_with_a_live_worker_is_waited_for(tmp_path):
    dvc = _fake_dvc(
        tmp_path, tasks=[("0000000", "keyworld-20", "Success"), ("0000001", "keyworld-10", "Running")], workers=1
    )
    env = dict(os.environ)
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 1) == set()
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 0) == {("0000001", "keyworld-10")}
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Queued"}, 0) == set()
    assert clear_orphans(tmp_path / "repo", ["keyworld-10"], dvc, env) == []
    # a worker alive, but the experiment's own process gone without an exit status: orphaned too
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    record = tmp_path / "repo" / ".dvc" / "tmp" / "exps" / "run" / "0000001abcdef" / "0000001abcdef.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"pid": gone.pid, "stdin": None, "stdout": None, "stderr": None, "returncode": None}))
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 1) == {("0000001", "keyworld-10")}
    record.write_text(json.dumps({"pid": os.getpid(), "returncode": None}))  # alive: still running
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 1) == set()
    # a worker busy with the task does not answer celery's ping: DVC shows 0 workers, the process is alive
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 0) == set()
    # the experiment ended but no worker is left to record it: orphaned
    record.write_text(json.dumps({"pid": gone.pid, "returncode": 0}))
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 0) == {("0000001", "keyworld-10")}
    assert orphaned_tasks(tmp_path / "repo", {("0000001", "keyworld-10"): "Running"}, 1) == set()
    state = _state(tmp_path)
    state["workers"] = 0  # the worker is killed with its experiment: the wait ends, naming the task as orphaned
    (tmp_path / "bin" / "queue.json").write_text(json.dumps(state))
    record.write_text(json.dumps({"pid": gone.pid, "returncode": None}))
    before = {("0000000", "keyworld-20")}
    assert wait_for(tmp_path / "repo", ["keyworld-10"], before, dvc, env, poll_s=0.01) == {"keyworld-10": ORPHANED}


def test_a_long_task_under_a_busy_worker_that_shows_0_workers_is_waited_for(tmp_path):
    """DVC's worker runs one task at a time and answers no ping meanwhile, so ``dvc queue status`` prints
    "0 active, 0 idle" for as long as the experiment runs; the wait follows the experiment's own process."""
    dvc = _fake_dvc(tmp_path, tasks=[("0000001", "keyworld-10", "Running")], workers=0)
    runner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    record = tmp_path / "repo" / ".dvc" / "tmp" / "exps" / "run" / "0000001abcdef" / "0000001abcdef.json"
    record.parent.mkdir(parents=True)
    record.write_text(json.dumps({"pid": runner.pid, "returncode": None}))
    state = _state(tmp_path)
    state["succeed_after"] = 5  # the experiment succeeds after five polls that showed no worker
    (tmp_path / "bin" / "queue.json").write_text(json.dumps(state))
    try:
        states = wait_for(tmp_path / "repo", ["keyworld-10"], set(), dvc, dict(os.environ), poll_s=0.01)
    finally:
        runner.kill()
        runner.wait()
    assert _state(tmp_path)["calls"].count("queue status") == 6
    assert states == {"keyworld-10": "Success"}


DAEMON_START = r"""
elif args[:2] == ["queue", "start"]:  # DVC's way: a worker is left running, holding the stdout it was given
    import subprocess
    flag = state_file.with_name("release")
    wait = f"import os, time\nwhile not os.path.exists({str(flag)!r}): time.sleep(0.05)"
    subprocess.Popen([sys.executable, "-c", wait])
    state["tasks"] = [[t, n, "Success" if s == "Queued" else s] for t, n, s in state["tasks"]]
    state["workers"] = 1
"""


def test_restarting_a_worker_does_not_wait_for_it(tmp_path):
    """``wait_for`` starts a worker again when none is left with tasks queued; DVC's `queue start` returns while
    the worker it forked lives on with its stdout, so reading that output would hang until the worker ends."""
    import threading

    dvc = _fake_dvc(tmp_path, tasks=[("0000000", "keyworld-10", "Queued")], workers=0)
    script = open(dvc).read()
    start = script.index('elif args[:2] == ["queue", "start"]')
    end = script.index('elif args[:2] == ["queue", "logs"]')
    open(dvc, "w").write(script[:start] + DAEMON_START.lstrip("\n") + script[end:])
    result = {}
    waiting = threading.Thread(
        target=lambda: result.update(wait_for(tmp_path / "repo", ["keyworld-10"], set(), dvc, dict(os.environ), 0.01))
    )
    waiting.start()
    try:
        waiting.join(timeout=60)  # a hang guard, not a timing: the fixed wait returns within a few polls
        assert not waiting.is_alive(), "wait_for blocked on the output of the worker it started"
    finally:
        (tmp_path / "bin" / "release").touch()  # let the stand-in worker end either way
        waiting.join()
    assert result == {"keyworld-10": "Success"}
    assert "queue start --jobs 1" in _state(tmp_path)["calls"]
