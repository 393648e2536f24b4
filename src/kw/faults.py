"""Named fault points: deterministic "the machine died here" for the kill-and-rerun tests.

Long stages call :func:`fault_point` at the moments a crash is most damaging (a task file half-way through a
suite, an episode appended, a checkpoint saved, a finished artifact about to be renamed into place). With
``KW_KILL_AT=<point>[#<n>]`` in the environment, the ``n``-th time (default 1) the process reaches ``<point>`` it
sends SIGKILL to its whole process group: ``dvc repro`` and its stage die together, as on a lost node or an OOM
kill, with no chance to clean up. Unset (always, outside tests), a point costs one dictionary lookup.

Points: ``simulate.task``, ``prepare.episode``, ``keyframes.split``, ``<training stage>.checkpoint`` (after a
checkpoint is published, e.g. ``train_gap.checkpoint``), ``<training stage>.checkpoint_rename`` (a checkpoint
complete under its temporary name), ``rollout.batch``, and
``io.rename:<name>`` (artifact ``<name>`` complete under its temporary name, see :func:`kw.io.atomic_path`).
"""

from __future__ import annotations

import os
import signal
from collections import Counter

ENV = "KW_KILL_AT"
_hits: Counter = Counter()


def parse(spec: str) -> tuple[str, int]:
    """``"prepare.episode#3"`` -> ``("prepare.episode", 3)``; a bare name means the first hit."""
    name, _, count = spec.partition("#")
    if not name or (count and not count.isdigit()) or (count and int(count) < 1):
        raise ValueError(f"{ENV}={spec!r}: expected <point> or <point>#<n> with n >= 1")
    return name, int(count or 1)


def fault_point(name: str) -> None:
    """Die here (SIGKILL to the process group) if ``KW_KILL_AT`` names this point and hit count."""
    spec = os.environ.get(ENV)
    if not spec:
        return
    target, count = parse(spec)
    if target != name:
        return
    _hits[name] += 1
    if _hits[name] == count:
        os.killpg(os.getpgrp(), signal.SIGKILL)
