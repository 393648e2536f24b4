import json

import h5py
import numpy as np
import pytest

from conftest import marked_demo, write_libero
from kw.data.libero import (LiberoFormatError, demo_keys, instruction_from_filename, iter_suites,
                            iter_task_episodes, open_task_file, read_instruction, task_name)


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
        "ee_pos": 3, "ee_ori": 3, "ee_states": 6, "gripper_states": 2, "joint_states": 7, "robot_states": 9}


def test_demo_numbers_sort_numerically(tmp_path):
    demo = marked_demo(10)
    p = write_libero(tmp_path / "t_demo.hdf5", {"demo_10": demo, "demo_2": demo, "demo_0": demo, "mask": demo})
    with h5py.File(p) as f:
        assert demo_keys(f, p) == ["demo_0", "demo_2", "demo_10"]


@pytest.mark.parametrize("info, expected", [
    ({"language_instruction": '"put the bowl on the plate"'}, "put the bowl on the plate"),
    ({"language_instruction": "  open   the drawer "}, "open the drawer"),
    ({"language_instruction": ""}, "turn on the stove"),
    ({"problem_name": "x"}, "turn on the stove"),
    ("omit", "turn on the stove"),
    ({"language_instruction": "pick the \u00e9clair & the 'cup' \u2014 now"}, "pick the \u00e9clair & the 'cup' \u2014 now"),
])
def test_instruction(tmp_path, info, expected):
    p = write_libero(tmp_path / "KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5", {"demo_0": marked_demo(5)},
                     problem_info=info)
    with h5py.File(p) as f:
        assert read_instruction(f, p) == expected


def test_filename_helpers():
    assert task_name("a/LIVING_ROOM_SCENE2_put_both_the_soup_demo.hdf5") == "LIVING_ROOM_SCENE2_put_both_the_soup"
    assert instruction_from_filename("LIVING_ROOM_SCENE2_put_both_the_soup_demo.hdf5") == "put both the soup"


def _bad(mutate):
    demo = marked_demo(20)
    mutate(demo)
    return demo


BAD_EPISODES = {
    "missing key": (lambda d: d.pop("obs/joint_states"), "demo_0/obs/joint_states: missing"),
    "wrong action width": (lambda d: d.update(actions=np.zeros((20, 6))), "demo_0/actions: shape (20, 6)"),
    "wrong image dtype": (lambda d: d.update({"obs/agentview_rgb": d["obs/agentview_rgb"].astype(np.float32)}),
                          "demo_0/obs/agentview_rgb: dtype float32, expected uint8"),
    "image without channels": (lambda d: d.update({"obs/agentview_rgb": d["obs/agentview_rgb"][..., 0]}),
                               "demo_0/obs/agentview_rgb: shape (20, 64, 64)"),
    "nan state": (lambda d: d["obs/ee_pos"].__setitem__((7, 1), np.nan),
                  "demo_0/obs/ee_pos: non-finite value nan at step 7"),
    "inf state": (lambda d: d["robot_states"].__setitem__((3, 0), np.inf), "demo_0/robot_states: non-finite"),
    "string states": (lambda d: d.update({"obs/ee_ori": np.array([["a"] * 3] * 20, dtype="S1")}),
                      "demo_0/obs/ee_ori: dtype |S1"),
    "length mismatch": (lambda d: d.update({"obs/gripper_states": np.zeros((19, 2))}),
                        "demo_0/obs/gripper_states: 19 steps, but actions has 20"),
    "image length mismatch": (lambda d: d.update({"obs/agentview_rgb": d["obs/agentview_rgb"][:5]}),
                              "demo_0/obs/agentview_rgb: 5 steps, but actions has 20"),
    "empty episode": (lambda d: d.update({k: v[:0] for k, v in d.items()}), "demo_0/actions: empty episode"),
}


@pytest.mark.parametrize("case", sorted(BAD_EPISODES))
def test_bad_episode_is_named(tmp_path, case):
    mutate, message = BAD_EPISODES[case]
    p = write_libero(tmp_path / "libero_90" / "T_demo.hdf5", {"demo_0": _bad(mutate)})
    with pytest.raises(LiberoFormatError) as err:
        list(iter_task_episodes(p, "libero_90"))
    assert str(p) in str(err.value) and message in str(err.value)


def test_group_where_dataset_expected(tmp_path):
    p = write_libero(tmp_path / "T_demo.hdf5", {"demo_0": marked_demo(5)})
    with h5py.File(p, "a") as f:
        del f["data/demo_0/actions"]
        f.create_group("data/demo_0/actions")
    with pytest.raises(LiberoFormatError, match="demo_0/actions: expected a dataset"):
        list(iter_task_episodes(p, "libero_90"))


def test_truncated_and_non_hdf5_files(tmp_path):
    good = write_libero(tmp_path / "good_demo.hdf5", {"demo_0": marked_demo(50)})
    truncated = tmp_path / "truncated_demo.hdf5"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    text = tmp_path / "text_demo.hdf5"
    text.write_text("not hdf5")
    for p in (truncated, text):
        with pytest.raises(LiberoFormatError, match="not a readable HDF5 file") as err:
            open_task_file(p)
        assert str(p) in str(err.value)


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
