"""The paper's experiments as ``dvc exp run`` variants of the one pipeline (paper section 4): KeyWorld-10/20/40
(RDP key frames at 10/20/40%), Uniform-20 (the ablation) and frame-to-frame (``keyframe_ratio=1.0``).

:func:`run_variants` puts each on DVC's experiment queue (``dvc exp run --queue -n <name> -S ...``) and starts
``jobs`` workers (``dvc queue start --jobs N``). DVC runs every experiment in a temporary copy of the repository and
reruns only what its params invalidate, so the workspace is never touched; ``dvc queue status`` and
``dvc exp show`` show progress as for any experiment. Each finished experiment's results are read back from its own
commit (metrics from git, the per-episode table and a few rollout videos from DVC's cache with
``dvc get --rev``) into ``reports/paper/runs/<name>/``, with the commit it ran from (``provenance.json``). The report
shows only variants that ran the pipeline KeyWorld-20 ran (:func:`comparable_runs`: the same code deps of every
stage, dvc.yaml and params.yaml), so ``kw paper --only NAMES`` can rerun it in parts; a failed one is named in one
line, with its log kept there, and the others still finish. The videos (``videos.npz``) are git-ignored: the page's
MP4s are made from them, and ``make paper`` remakes them.
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import pandas as pd

from kw.errors import InputError
from kw.report.experiments import dvc_command, experiment_commits


@dataclass(frozen=True)
class Variant:
    name: str
    overrides: Sequence[str]


VARIANTS = (
    Variant("keyworld-20", ("keyframe_ratio=0.2", "keyframes.selection=rdp")),
    Variant("keyworld-10", ("keyframe_ratio=0.1", "keyframes.selection=rdp")),
    Variant("keyworld-40", ("keyframe_ratio=0.4", "keyframes.selection=rdp")),
    Variant("uniform-20", ("keyframe_ratio=0.2", "keyframes.selection=uniform")),
    Variant("frame-to-frame", ("keyframe_ratio=1.0", "keyframes.selection=rdp")),
)
RUNS = Path("reports/paper/runs")
STRIPS = 3  # episodes shown as frame strips (the first of the rollout)
VIDEOS_PER_SUITE = 1  # episodes per suite kept as videos for index.html
DONE = ("Success", "Failed")  # the end states of `dvc queue status`
ORPHANED = "Orphaned"  # ours: "Running" in `dvc queue status`, but no live process runs it (a killed worker)
REFERENCE = "keyworld-20"  # the variant the others are compared with, and whose pipeline they must share


def run_variants(
    repo: str | Path,
    variants: Sequence[Variant] = VARIANTS,
    extra: Sequence[str] = (),
    dvc: str = "",
    jobs: int = 1,
    poll_s: float = 5.0,
) -> List[str]:
    """Queue every variant, run the queue on ``jobs`` workers, and keep each finished variant's metrics, episode
    table and rollout videos. Returns the names of the variants that failed (each named on stderr with its log)."""
    if jobs < 1:
        raise InputError(f"--jobs={jobs}: must be >= 1 (queue workers running variants at once)")
    repo, dvc = Path(repo), dvc or dvc_command()
    env = worker_env(jobs, dvc)
    clear_orphans(repo, [v.name for v in variants], dvc, env)
    before = set(queue_status(repo, dvc, env)[0])
    for v in variants:
        subprocess.run([dvc, "exp", "remove", v.name], cwd=repo, capture_output=True, env=env)  # a rerun replaces it
        args = [dvc, "exp", "run", "--queue", "-n", v.name]
        for o in (*v.overrides, *extra):
            args += ["-S", o]
        print("$", " ".join(args), flush=True)
        queued = subprocess.run(args, cwd=repo, env=env, capture_output=True, text=True)
        if queued.returncode:
            raise InputError(
                f"make paper: variant {v.name} ({' '.join((*v.overrides, *extra))}) could not be queued: "
                f"{' '.join(queued.stderr.split())[:300]}"
            )
    print(f"$ {dvc} queue start --jobs {jobs}  (progress: dvc queue status, dvc exp show)", flush=True)
    subprocess.run(
        [dvc, "queue", "start", "--jobs", str(jobs)], cwd=repo, check=True, env=env, stdout=subprocess.DEVNULL
    )
    states = wait_for(repo, [v.name for v in variants], before, dvc, env, poll_s, jobs)
    failed = []
    for v in variants:
        out = repo / RUNS / v.name
        if states[v.name] == "Success":
            collect_variant(repo, v.name, out, dvc, env)
            continue
        failed.append(v.name)
        if states[v.name] == ORPHANED:
            print(f"make paper: variant {v.name}: {orphan_advice(v.name)}", file=sys.stderr, flush=True)
            continue
        out.mkdir(parents=True, exist_ok=True)
        log = subprocess.run([dvc, "queue", "logs", v.name], cwd=repo, capture_output=True, text=True, env=env)
        (out / "failed.log").write_text(log.stdout + log.stderr)
        last = next((line for line in reversed(log.stdout.splitlines()) if line.strip()), "")
        print(
            f"make paper: variant {v.name} failed ({' '.join(v.overrides)}); log: {out / 'failed.log'} "
            f"(last line: {last.strip()[:200]})",
            file=sys.stderr,
            flush=True,
        )
    (repo / RUNS).mkdir(parents=True, exist_ok=True)
    (repo / RUNS / "machine.json").write_text(json.dumps(machine(repo), indent=2))
    return failed


def worker_env(jobs: int, dvc: str) -> Dict[str, str]:
    """The environment the queue's workers inherit: ``dvc``'s folder first on PATH (a worker runs ``dvc`` by
    name), and the CPU's threads shared out between ``jobs`` workers unless OMP_NUM_THREADS is set."""
    env = dict(os.environ)
    folder = str(Path(dvc).parent) if os.sep in dvc else str(Path(sys.executable).parent)
    env["PATH"] = folder + os.pathsep + env.get("PATH", "")
    if jobs > 1 and "OMP_NUM_THREADS" not in env:
        env["OMP_NUM_THREADS"] = str(max(1, (os.cpu_count() or 1) // jobs))
    return env


def queue_status(repo: Path, dvc: str, env: Dict[str, str]) -> Tuple[Dict[tuple, str], Optional[int]]:
    """``({(task, name): status}, workers alive)`` from ``dvc queue status`` (rows: task, name, created, status;
    then a ``Worker status: A active, I idle`` line)."""
    out = subprocess.run([dvc, "queue", "status"], cwd=repo, capture_output=True, text=True, env=env).stdout
    found = re.search(r"Worker status: (\d+) active, (\d+) idle", out)
    workers = int(found.group(1)) + int(found.group(2)) if found else None
    tasks, columns = {}, None
    for line in out.splitlines():
        if line.startswith("Task") and "Name" in line and "Created" in line:  # the columns are aligned to it
            columns = line.index("Name"), line.index("Created")
            continue
        cells = line.split()
        if columns and len(cells) >= 3 and cells[-1] in ("Queued", "Running", *DONE):
            tasks[(cells[0], line[columns[0] : columns[1]].strip())] = cells[-1]
    return tasks, workers


def orphan_advice(name: str) -> str:
    """The one line for a task a killed worker left "Running": what happened, and how to clear and rerun it."""
    return (
        f"its queue task is 'Running' but no live worker runs it (its worker was killed); clear it with "
        f"`dvc queue kill {name}` (or `dvc exp remove {name}`), or rerun it with `kw paper --only {name}`, "
        "which clears it first"
    )


def orphaned_tasks(repo: Path, tasks: Dict[tuple, str], workers: Optional[int]) -> set:
    """The ``(task, name)`` keys of ``tasks`` that ``dvc queue status`` calls "Running" although nothing runs
    them. The experiment's own process record (under ``.dvc/tmp/exps/run/``, named by the full revision the task
    id begins) decides: orphaned if its pid is gone without an exit status, or if it ended and no worker is left
    to report it. Without a record, orphaned only if no worker is alive. DVC's worker count alone cannot decide:
    a worker busy with a task does not answer celery's ping, so ``dvc queue status`` shows 0 workers all the
    while a long experiment runs."""
    from kw.io import pid_alive

    running = [key for key, state in tasks.items() if state == "Running"]
    if not running or workers is None:
        return set()
    records = repo / ".dvc" / "tmp" / "exps" / "run"
    out = set()
    for task, name in running:
        processes = []
        for info in sorted(records.glob(f"{task}*/{task}*.json")) if records.is_dir() else ():
            try:
                processes.append(json.loads(info.read_text()))
            except (OSError, ValueError):
                continue
        if not processes:
            if workers == 0:
                out.add((task, name))
            continue
        for process in processes:
            ended = process.get("returncode") is not None
            alive = isinstance(process.get("pid"), int) and pid_alive(process["pid"])
            if (not ended and not alive) or (ended and workers == 0):
                out.add((task, name))
    return out


def clear_orphans(repo: Path, names: Sequence[str], dvc: str, env: Dict[str, str]) -> List[str]:
    """Before queuing ``names`` again: mark each of their tasks that a killed worker left "Running" as failed
    (``dvc queue kill``, which DVC applies to a task whose process is gone), so the rerun replaces it."""
    tasks, workers = queue_status(repo, dvc, env)
    cleared = sorted({name for _, name in orphaned_tasks(repo, tasks, workers) if name in names})
    for name in cleared:
        print(
            f"make paper: {name} was left 'Running' by a killed worker; clearing it (dvc queue kill {name}) and "
            "queuing it again",
            flush=True,
        )
        subprocess.run([dvc, "queue", "kill", name], cwd=repo, env=env, capture_output=True)
    return cleared


def wait_for(
    repo: Path, names: Sequence[str], before: set, dvc: str, env: Dict[str, str], poll_s: float, jobs: int = 1
) -> Dict[str, str]:
    """Poll the queue until the tasks queued since ``before`` for ``names`` are done; print each change of state.
    Workers that went away with tasks still queued are started again. A task seen "Running" with nothing running
    it on two polls in a row (:func:`orphaned_tasks`: its worker was killed) is done as ``ORPHANED``, so a kill
    never leaves ``make paper`` waiting. Returns ``{name: "Success" | "Failed" | "Orphaned"}``."""
    shown: Dict[str, str] = {}
    suspects: set = set()
    while True:
        tasks, workers = queue_status(repo, dvc, env)
        ours_keys = {key for key in tasks if key[1] in names and key not in before}
        orphans = orphaned_tasks(repo, {k: tasks[k] for k in ours_keys}, workers)
        confirmed, suspects = orphans & suspects, orphans
        ours = {name: (ORPHANED if (task, name) in confirmed else tasks[(task, name)]) for task, name in ours_keys}
        if workers == 0 and "Queued" in ours.values():
            # not captured: `dvc queue start` leaves its worker running with the stdout it was given, so a pipe
            # would never reach end-of-file and the wait would hang while the worker lives
            subprocess.run([dvc, "queue", "start", "--jobs", str(jobs)], cwd=repo, env=env, stdout=subprocess.DEVNULL)
        for name, state in sorted(ours.items()):
            if shown.get(name) != state:
                done = sum(s in (*DONE, ORPHANED) for s in ours.values())
                print(f"make paper: {name} {state.lower()} ({done}/{len(names)} done)", flush=True)
        shown = ours
        if len(ours) == len(names) and all(s in (*DONE, ORPHANED) for s in ours.values()):
            return ours
        time.sleep(poll_s)


def collect_variant(repo: Path, name: str, out: Path, dvc: str, env: Dict[str, str]) -> None:
    """From experiment ``name``'s commit: its metrics (git), episode table and three rollout videos (DVC's cache,
    ``dvc get --rev``) into ``out``."""
    import h5py

    from kw.data.prepared_split import PreparedDataset
    from kw.report.site import episodes_per_suite

    commits = experiment_commits(repo, name)
    if len(commits) != 1:
        raise RuntimeError(f"make paper: {len(commits)} experiments named {name} after the queue ran")
    commit = commits[0]
    out.mkdir(parents=True, exist_ok=True)
    baseline = subprocess.run(
        ["git", "rev-parse", f"{commit}^"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout.strip()
    (out / "provenance.json").write_text(
        json.dumps({"experiment": commit, "baseline": baseline, "timed_on": timed_on(machine(repo))}, indent=2)
    )
    for rel in ("metrics/eval.json", "metrics/timing.json"):
        shown = subprocess.run(["git", "show", f"{commit}:{rel}"], cwd=repo, capture_output=True, check=True)
        (out / Path(rel).name).write_bytes(shown.stdout)
    with tempfile.TemporaryDirectory(dir=repo / ".dvc" / "tmp") as tmp:
        files = {
            "episodes.csv": "reports/evaluate/episodes.csv",
            "rollout.h5": "data/rollout/rollout.h5",
            "eval.h5": "data/prepared/eval.h5",
        }
        for local, rel in files.items():
            subprocess.run(
                [dvc, "get", ".", rel, "--rev", commit, "-o", str(Path(tmp) / local)],
                cwd=repo,
                check=True,
                capture_output=True,
                env=env,
            )
        shutil.copy2(Path(tmp) / "episodes.csv", out / "episodes.csv")
        with h5py.File(Path(tmp) / "rollout.h5", "r") as f:  # videos for the strips and the page
            episodes = f["episode"][()]
            with PreparedDataset(Path(tmp) / "eval.h5") as ds:
                suite_of = ds.column("suite")
            per_suite = episodes_per_suite([suite_of[int(e)] for e in episodes], VIDEOS_PER_SUITE)
            keep = sorted(set(range(min(STRIPS, len(episodes)))) | {i for rows in per_suite.values() for i in rows})
            np.savez_compressed(
                out / "videos.npz",
                keyworld=f["keyworld"][keep],
                oracle=f["oracle"][keep],
                gaps=f["gaps"][keep],
                episode=episodes[keep],
            )
    (out / "failed.log").unlink(missing_ok=True)  # an earlier failure's log, now superseded


def cpu_model() -> str:
    """The processor's name and widest vector instructions, from ``/proc/cpuinfo`` on Linux (``"AMD EPYC
    (AVX-512)"``: one model name can cover machines of both widths, which time differently);
    ``platform.processor()`` elsewhere."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "cpu"
    name = next(
        (line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name")),
        platform.processor() or "cpu",
    )
    flags = set(next((line.split(":", 1)[1].split() for line in info.splitlines() if line.startswith("flags")), []))
    widest = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else None
    return f"{name} ({widest})" if widest else name


def machine(repo: str | Path = ".") -> dict:
    """Where ``make paper`` runs: the profile, the machine (architecture, processor, cores), the device and, on the
    CPU, the kernels torch runs (capped at AVX2 by :mod:`kw` unless ``KW_CPU_ISA=native``)."""
    import yaml

    params = yaml.safe_load((Path(repo) / "params.yaml").read_text())
    try:
        import torch

        device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "CPU"
        kernels = torch.backends.cpu.get_cpu_capability()
    except Exception:  # pragma: no cover - torch is a dependency
        device, kernels = "CPU", "unknown"
    return {
        "profile": params.get("profile"),
        "machine": f"{platform.machine()}, {cpu_model()}, {os.cpu_count()} cores",
        "device": device,
        "cpu_kernels": kernels,
        "python": platform.python_version(),
    }


def timed_on(info: dict) -> str:
    """What a variant's times depend on, from :func:`machine`: ``"x86_64, AMD EPYC, 2 cores, CPU (AVX2 kernels)"``."""
    kernels = f" ({info['cpu_kernels']} kernels)" if info.get("cpu_kernels") and info["device"] == "CPU" else ""
    return f"{info['machine']}, {info['device']}{kernels}"


def load_runs(runs: Path) -> Dict[str, dict]:
    """Per variant folder: its ``metrics`` (eval + timing), ``episodes`` table, ``baseline`` commit and the machine
    its times were ``timed_on`` (each None for a run collected before it was recorded)."""

    def read(p: Path) -> dict:
        provenance = json.loads((p / "provenance.json").read_text()) if (p / "provenance.json").is_file() else {}
        return {
            "metrics": {
                **json.loads((p / "eval.json").read_text()),
                # times: their own file
                **(json.loads((p / "timing.json").read_text()) if (p / "timing.json").is_file() else {}),
            },
            "episodes": pd.read_csv(p / "episodes.csv"),
            "baseline": provenance.get("baseline"),
            "timed_on": provenance.get("timed_on"),
        }

    return {p.name: read(p) for p in sorted(runs.iterdir()) if (p / "eval.json").is_file()}


def pipeline_files(repo: str | Path, commit: str) -> List[str]:
    """What the pipeline at ``commit`` depends on: every stage's deps in its dvc.yaml (templated ones left out: they
    name data, not code), dvc.yaml and params.yaml."""
    import yaml

    shown = subprocess.run(["git", "show", f"{commit}:dvc.yaml"], cwd=repo, capture_output=True, text=True)
    stages = (yaml.safe_load(shown.stdout) or {}).get("stages", {}) if shown.returncode == 0 else {}
    deps = set()
    for stage in stages.values():
        for dep in (stage.get("do", stage) or {}).get("deps", []):
            if isinstance(dep, str) and "${" not in dep:
                deps.add(dep)
    return sorted(deps | {"dvc.yaml", "params.yaml"})


def comparable_runs(repo: str | Path, runs: Dict[str, dict]) -> Tuple[Dict[str, dict], List[str]]:
    """``(shown, sentences)``: the runs whose pipeline (:func:`pipeline_files`) at the commit they ran from is the
    one ``REFERENCE`` ran (the first recorded run's when it has no record; every run when none has one), and the
    report's sentences on where they ran and which were left out, and why."""
    named = {n: r.get("baseline") for n, r in runs.items()}
    reference = named.get(REFERENCE) or next((b for b in named.values() if b), None)
    if reference is None:
        return runs, ["No variant recorded the commit it ran from."]
    files = pipeline_files(repo, reference)
    shown, unrecorded, differing = {}, [], {}
    for name, run in runs.items():
        baseline = named[name]
        if baseline is None:
            unrecorded.append(name)
            continue
        if baseline != reference:
            diff = subprocess.run(
                ["git", "diff", "--name-only", reference, baseline, "--", *files],
                cwd=repo,
                capture_output=True,
                text=True,
            )
            changed = diff.stdout.split() if diff.returncode == 0 else [f"commit {baseline[:7]} unknown here"]
            if changed:
                differing[name] = changed
                continue
        shown[name] = run
    commits = list(dict.fromkeys(named[n][:7] for n in shown))  # in the order the variants are shown
    said = [
        f"The variants shown ran from commit `{commits[0]}`."
        if len(commits) == 1
        else f"The variants shown ran from commits {', '.join(f'`{c}`' for c in commits)}, with the same pipeline (the "
        "stages' code deps, dvc.yaml and params.yaml)."
    ]
    if unrecorded:
        said.append(
            f"**Left out: {', '.join(unrecorded)}**, which ran before commits were recorded, maybe with "
            f"another pipeline (rerun: `kw paper --only {' '.join(unrecorded)}`)."
        )
    for name, changed in differing.items():
        said.append(
            f"**Left out: {name}**, whose pipeline differs from {REFERENCE}'s in "
            f"{', '.join(changed[:6])}{' ...' if len(changed) > 6 else ''} (rerun: `kw paper --only {name}`)."
        )
    return shown, said
