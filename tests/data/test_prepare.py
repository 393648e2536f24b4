import hashlib
import os
import time
from pathlib import Path

import numpy as np
import pytest

from libero_writer import marked_demo
from kw.data.config import PrepareConfig
from kw.data.prepare import frame_steps, prepare_dataset
from kw.data.prepared_split import PreparedDataset
from kw.errors import InputError
from kw.io import read_json
from kw.readers.libero import LiberoFormatError

SMALL = dict(height=32, width=32, train_suites=["libero_90"], eval_suites=["libero_10"])


def _two_suites(make_libero, train_demos, eval_demos=None):
    make_libero("libero_90", "KITCHEN_SCENE1_lift_the_cube", train_demos)
    make_libero(
        "libero_10",
        "LIVING_ROOM_SCENE1_stack_the_cubes",
        eval_demos or {"demo_0": marked_demo(90)},
        instruction="stack the cubes",
    )


def test_prepare_flip_resample_and_alignment(tmp_path, make_libero):
    _two_suites(make_libero, {"demo_0": marked_demo(200, idle=7), "demo_3": marked_demo(120)})
    meta = prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))
    assert meta["counts"] == {
        "episodes_in": 3,
        "episodes_out": 3,
        "dropped_too_short": 0,
        "dropped_bad_episode": 0,
        "dropped_bad_file": 0,
    }
    with PreparedDataset(tmp_path / "out" / "train.h5") as ds:
        assert len(ds) == 2 and ds.fps == 16 and ds.num_frames == 81
        ep = ds[0]
        assert ep.frames.shape == (81, 32, 32, 3) and ep.frames.dtype == np.uint8
        assert (ep.demo, ep.suite, ep.raw_steps, ep.kept_steps) == ("demo_0", "libero_90", 200, 193)
        assert ep.source == "libero_90/KITCHEN_SCENE1_lift_the_cube_demo.hdf5"
        assert ep.instruction == "lift the red cube"
        # 193 kept steps (7..199) spread over 81 frames: first and last kept, no idle step, no repeat.
        assert ep.steps[0] == 7 and ep.steps[-1] == 199 and np.all(np.diff(ep.steps) > 0)
        # Upright: the mark is in the top-left; its value is the raw step the frame came from.
        assert (ep.frames[:, 0, 0, 0] == ep.steps % 250 + 1).all()
        assert (ep.frames[:, -1, -1] == 0).all()
        # States sampled at the same instants as the frames (column 0 holds the step index).
        for name, arr in ep.states.items():
            np.testing.assert_array_equal(arr[:, 0], ep.steps, err_msg=name)
    with PreparedDataset(tmp_path / "out" / "eval.h5") as ds:
        assert ds.column("suite") == ["libero_10"] and ds.column("instruction") == ["stack the cubes"]
    assert read_json(tmp_path / "out" / "meta.json")["counts"]["episodes_out"] == 3


def test_frame_steps_drops_short_episodes():
    a = marked_demo(100, idle=30)["actions"]
    assert len(frame_steps(a, PrepareConfig())) == 0  # 70 kept < 81
    assert len(frame_steps(a, PrepareConfig(min_steps=81, frames=60))) == 0
    assert frame_steps(a, PrepareConfig(frames=41, min_steps=41)).tolist()[:3] == [30, 32, 33]


def test_short_episodes_are_counted(tmp_path, make_libero):
    _two_suites(make_libero, {"demo_0": marked_demo(100, idle=30), "demo_1": marked_demo(100)})
    meta = prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))
    assert meta["counts"]["dropped_too_short"] == 1 and meta["counts"]["episodes_out"] == 2
    assert meta["suites"]["libero_90"] == {"episodes_in": 2, "episodes_out": 1}


def _nan_demo():
    d = marked_demo(100)
    d["obs/joint_states"][50, 3] = np.nan
    return d


def test_bad_episode_raises_or_is_counted(tmp_path, make_libero):
    _two_suites(make_libero, {"demo_0": marked_demo(100), "demo_1": _nan_demo()})
    with pytest.raises(LiberoFormatError, match="demo_1/obs/joint_states: non-finite value nan at step 50"):
        prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob("out.tmp-*"))
    meta = prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL, on_bad_episode="skip"))
    assert meta["counts"]["dropped_bad_episode"] == 1 and meta["counts"]["episodes_out"] == 2


def test_bad_file_skipped_when_asked(tmp_path, make_libero):
    _two_suites(make_libero, {"demo_0": marked_demo(100)})
    (tmp_path / "raw" / "libero_90" / "BROKEN_demo.hdf5").write_bytes(b"\x89HDF\r\n garbage")
    with pytest.raises(LiberoFormatError, match="BROKEN_demo.hdf5: not a readable HDF5 file"):
        prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))
    meta = prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL, on_bad_episode="skip"))
    assert meta["counts"]["dropped_bad_file"] == 1 and meta["counts"]["episodes_out"] == 2


def test_failure_keeps_the_previous_artifact(tmp_path, make_libero):
    _two_suites(make_libero, {"demo_0": marked_demo(100)})
    prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))
    before = (tmp_path / "out" / "train.h5").read_bytes()
    make_libero("libero_90", "ZZZ_broken", {"demo_0": _nan_demo()})
    with pytest.raises(LiberoFormatError):
        prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))
    assert (tmp_path / "out" / "train.h5").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "raw"]


def test_nothing_survives_is_an_error(tmp_path, make_libero):
    _two_suites(make_libero, {"demo_0": marked_demo(60)}, {"demo_0": marked_demo(60)})
    with pytest.raises(
        InputError,
        match=r"no train episode \(libero_90\) survived.*"
        r"e.g. libero_90/\S+ demo_0 \(60 steps\)",
    ):
        prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL))


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_prepare_is_byte_deterministic(procedural_root, tmp_path):
    cfg = PrepareConfig(height=32, width=32)
    prepare_dataset(procedural_root, tmp_path / "a", cfg)
    prepare_dataset(procedural_root, tmp_path / "b", cfg)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    with PreparedDataset(tmp_path / "a" / "eval.h5") as ds:
        assert sorted(set(ds.column("suite"))) == ["libero_10", "libero_goal", "libero_object", "libero_spatial"]


def _hanging_train_file(make_libero):
    from conftest import corrupt_global_heap

    _two_suites(make_libero, {"demo_0": marked_demo(120)})
    make_libero("libero_90", "KITCHEN_SCENE2_open_the_drawer", {"demo_0": marked_demo(110)})
    return corrupt_global_heap(make_libero("libero_90", "T", {"demo_0": marked_demo(120)}))


def test_a_task_file_that_hangs_libhdf5_ends_in_one_error_within_the_limit(tmp_path, make_libero):
    bad = _hanging_train_file(make_libero)
    start = time.monotonic()
    with pytest.raises(LiberoFormatError) as info:
        prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL, read_timeout_s=2))
    assert time.monotonic() - start < 30
    assert (
        str(info.value) == f"{bad}: reading did not finish within 2 s (a corrupt file can make libhdf5 loop); "
        "the reader was stopped"
    )
    assert not (tmp_path / "out").exists()
    meta = prepare_dataset(
        tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL, read_timeout_s=2, on_bad_episode="skip")
    )
    assert meta["counts"] == {
        "episodes_in": 3,
        "episodes_out": 3,
        "dropped_too_short": 0,
        "dropped_bad_episode": 0,
        "dropped_bad_file": 1,
    }
    assert "read_timeout_s" not in meta["params"]  # how it ran, not what it wrote


def test_ctrl_c_stops_prepare_stuck_in_a_corrupt_file(tmp_path, make_libero):
    """libhdf5's loop ignores SIGINT in the process that reads; the reader is a child, so the stage still stops."""
    import signal
    import subprocess
    import sys

    _hanging_train_file(make_libero)
    code = (
        "import sys; from kw.data.config import PrepareConfig; from kw.data.prepare import prepare_dataset; "
        f"prepare_dataset(sys.argv[1], sys.argv[2], PrepareConfig(**{SMALL!r}, read_timeout_s=600))"
    )
    # As a terminal's foreground job has it: SIGINT not ignored (a shell's background job would inherit SIG_IGN,
    # and Python then installs no KeyboardInterrupt handler). Its own session, so that nothing outlives the test.
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(tmp_path / "raw"), str(tmp_path / "out")],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        children = _reader_stuck(proc.pid)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode != 0 and "KeyboardInterrupt" in err
        time.sleep(1)
        assert not [pid for pid in children if Path(f"/proc/{pid}").exists() and "Z" not in _state(pid)]
        assert not (tmp_path / "out").exists()
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the stage and any child it left, if the test failed
        except ProcessLookupError:
            pass
        proc.wait()


def _reader_stuck(pid: int, limit_s: float = 120) -> list:
    """Wait until process ``pid`` has a child that has spun for 2 s of CPU (the reader, stuck in the corrupt file,
    after the good files were read); returns its children. On a loaded machine this takes longer than at rest."""
    ticks = os.sysconf("SC_CLK_TCK")
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        children = [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
        grandchildren = [
            int(g)
            for c in children
            if Path(f"/proc/{c}/task/{c}/children").exists()
            for g in Path(f"/proc/{c}/task/{c}/children").read_text().split()
        ]
        for reader in children + grandchildren:
            try:
                fields = Path(f"/proc/{reader}/stat").read_text().rsplit(")", 1)[1].split()
            except FileNotFoundError:
                continue
            if (int(fields[11]) + int(fields[12])) / ticks > 2.0:  # utime + stime
                return children + grandchildren
        time.sleep(0.5)
    raise AssertionError(f"no reader of process {pid} got stuck within {limit_s} s")


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return "X"


def test_heldin_demos_move_the_first_demos_of_each_training_task_to_eval(tmp_path, make_libero):
    _two_suites(make_libero, {f"demo_{i}": marked_demo(100 + 10 * i) for i in range(3)})
    make_libero(
        "libero_90",
        "KITCHEN_SCENE2_open_the_drawer",
        {f"demo_{i}": marked_demo(95) for i in (0, 2)},
        instruction="open the drawer",
    )
    meta = prepare_dataset(tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL, heldin_demos=1))
    with PreparedDataset(tmp_path / "out" / "train.h5") as ds:
        assert [(e.task, e.demo) for e in (ds[i] for i in range(len(ds)))] == [
            ("KITCHEN_SCENE1_lift_the_cube", "demo_1"),
            ("KITCHEN_SCENE1_lift_the_cube", "demo_2"),
            ("KITCHEN_SCENE2_open_the_drawer", "demo_2"),
        ]
    with PreparedDataset(tmp_path / "out" / "eval.h5") as ds:  # the held-out suites first, then the seen tasks
        assert [(e.suite, e.demo, e.raw_steps) for e in (ds[i] for i in range(len(ds)))] == [
            ("libero_10", "demo_0", 90),
            ("libero_90_heldin", "demo_0", 100),
            ("libero_90_heldin", "demo_0", 95),
        ]
    assert not (tmp_path / "out" / "heldin.h5").exists()
    assert meta["suites"]["libero_90"] == {"episodes_in": 5, "episodes_out": 5, "heldin_out": 2}


def test_validation_demos_follow_the_heldin_ones_as_a_split_of_their_own(tmp_path, make_libero):
    _two_suites(make_libero, {f"demo_{i}": marked_demo(100 + 10 * i) for i in range(4)})
    meta = prepare_dataset(
        tmp_path / "raw", tmp_path / "out", PrepareConfig(**SMALL, heldin_demos=1, validation_demos=2)
    )
    with PreparedDataset(tmp_path / "out" / "train.h5") as ds:
        assert [e.demo for e in (ds[i] for i in range(len(ds)))] == ["demo_3"]
    with PreparedDataset(tmp_path / "out" / "eval.h5") as ds:
        assert [(e.suite, e.demo) for e in (ds[i] for i in range(len(ds)))] == [
            ("libero_10", "demo_0"),
            ("libero_90_heldin", "demo_0"),
            ("libero_90_val", "demo_1"),
            ("libero_90_val", "demo_2"),
        ]
    assert meta["suites"]["libero_90"] == {"episodes_in": 4, "episodes_out": 4, "heldin_out": 1, "validation_out": 2}


def test_a_suite_named_heldin_is_refused():
    from kw.config import ConfigError

    with pytest.raises(ConfigError, match="_heldin"):
        PrepareConfig(eval_suites=["libero_90_heldin"])
    with pytest.raises(ConfigError, match="_val"):
        PrepareConfig(eval_suites=["libero_90_val"])
