import json

import h5py
import numpy as np
import pytest

from libero_writer import marked_demo, write_libero
from kw.errors import InputError
from kw.readers.libero import (
    LiberoFormatError,
    demo_keys,
    instruction_from_filename,
    iter_suites,
    iter_task_episodes,
    read_instruction,
    task_name,
)


def test_reads_procedural_files_with_gaps(procedural_root):
    files = list(iter_suites(procedural_root, ["libero_90"]))
    assert len(files) == 2
    episodes = list(iter_task_episodes(files[0][1], "libero_90"))
    numbers = [int(e.demo.split("_")[1]) for e in episodes]
    assert len(numbers) == 3 and numbers == sorted(numbers) and numbers != [0, 1, 2]  # a gap, in order
    ep = episodes[0]
    assert ep.instruction.startswith("pick up the ") and ep.suite == "libero_90"
    assert ep.frames.shape == (ep.num_steps, 64, 64, 3) and ep.frames.dtype == np.uint8
    assert {k: v.shape[1] for k, v in ep.states.items()} == {
        "ee_pos": 3,
        "ee_ori": 3,
        "ee_states": 6,
        "gripper_states": 2,
        "joint_states": 7,
        "robot_states": 9,
    }


def test_demo_numbers_sort_numerically(tmp_path):
    demo = marked_demo(10)
    p = write_libero(tmp_path / "t_demo.hdf5", {"demo_10": demo, "demo_2": demo, "demo_0": demo, "mask": demo})
    with h5py.File(p) as f:
        assert demo_keys(f, p) == ["demo_0", "demo_2", "demo_10"]


@pytest.mark.parametrize(
    "info, expected",
    [
        ({"language_instruction": '"put the bowl on the plate"'}, "put the bowl on the plate"),
        ({"language_instruction": "  open   the drawer "}, "open the drawer"),
        ({"language_instruction": ""}, "turn on the stove"),
        ({"problem_name": "x"}, "turn on the stove"),
        ("omit", "turn on the stove"),
        (
            {"language_instruction": "pick the \u00e9clair & the 'cup' \u2014 now"},
            "pick the \u00e9clair & the 'cup' \u2014 now",
        ),
    ],
)
def test_instruction(tmp_path, info, expected):
    p = write_libero(
        tmp_path / "KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5", {"demo_0": marked_demo(5)}, problem_info=info
    )
    with h5py.File(p) as f:
        assert read_instruction(f, p) == expected


def test_filename_helpers():
    assert task_name("a/LIVING_ROOM_SCENE2_put_both_the_soup_demo.hdf5") == "LIVING_ROOM_SCENE2_put_both_the_soup"
    assert instruction_from_filename("LIVING_ROOM_SCENE2_put_both_the_soup_demo.hdf5") == "put both the soup"


# Broken files and demos, through the prepare stage: tests/test_bad_input.py (one table for every stage).


def test_group_where_dataset_expected(tmp_path):
    p = write_libero(tmp_path / "T_demo.hdf5", {"demo_0": marked_demo(5)})
    with h5py.File(p, "a") as f:
        del f["data/demo_0/actions"]
        f.create_group("data/demo_0/actions")
    with pytest.raises(LiberoFormatError, match="demo_0/actions: expected a dataset"):
        list(iter_task_episodes(p, "libero_90"))


def test_missing_data_group_and_bad_problem_info(tmp_path):
    p = tmp_path / "x_demo.hdf5"
    with h5py.File(p, "w") as f:
        f.create_group("other")
    with pytest.raises(LiberoFormatError, match=r"x_demo.hdf5: data: missing group"):
        list(iter_task_episodes(p, "s"))
    q = write_libero(tmp_path / "y_demo.hdf5", {"demo_0": marked_demo(5)}, problem_info="{not json")
    with pytest.raises(LiberoFormatError, match=r"problem_info\]: not valid JSON"):
        list(iter_task_episodes(q, "s"))


def test_missing_suite_folder(tmp_path):
    with pytest.raises(LiberoFormatError, match="suite folder 'libero_10' not found"):
        list(iter_suites(tmp_path, ["libero_10"]))


def test_problem_info_json_attrs(procedural_root):
    p = next(iter_suites(procedural_root, ["libero_10"]))[1]
    with h5py.File(p) as f:
        info = json.loads(f["data"].attrs["problem_info"])
        assert ", then put the" in info["language_instruction"]
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "procedural"
        assert f["data"].attrs["bddl_file_name"].endswith(".bddl")


def test_check_root_names_what_is_missing(tmp_path):
    from kw.readers.libero import check_root

    with pytest.raises(InputError, match="LIBERO root not found"):
        check_root(tmp_path / "nowhere", {})
    (tmp_path / "downloads").mkdir()
    with pytest.raises(InputError, match="no LIBERO suite folder in it"):
        check_root(tmp_path, {})
    write_libero(tmp_path / "libero_90" / "A_demo.hdf5", {"demo_0": marked_demo(5)})
    (tmp_path / "libero_object").mkdir()
    splits = {"prepare.train_suites": ["libero_90"], "prepare.eval_suites": ["libero_object"]}
    with pytest.raises(
        InputError,
        match=r"libero_object: no \*.hdf5 task files \(suite 'libero_object' of "
        r"prepare.eval_suites\)",
    ):
        check_root(tmp_path, splits)
    with pytest.raises(
        InputError,
        match="suite 'libero_10' of prepare.eval_suites not found "
        r"\(this root holds libero_90, libero_object\)",
    ):
        check_root(tmp_path, {**splits, "prepare.eval_suites": ["libero_10"]})
    write_libero(tmp_path / "libero_object" / "B_demo.hdf5", {"demo_0": marked_demo(5)})
    check_root(tmp_path, splits)  # a root with only some of the five suites is fine
