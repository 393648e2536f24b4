"""Object accuracy by hand: kw.report.manual_check's export (videos and an empty sheet) and score (reading a
person's answers back); both run end to end in tests/e2e/test_libero_source.py."""

import pytest

from kw.errors import InputError
from kw.report.manual_check import EXPORT, check_rollout, score

HEADER = "video,episode,suite,task,demo,instruction,correct_object\n"


def _sheet(tmp_path, rows: str, header: str = HEADER):
    path = tmp_path / "labels.csv"
    path.write_text(header + rows)
    return path


def _exported_as_written(tmp_path, rows: str, header: str = HEADER):
    """A sheet and an export record listing exactly its rows' videos."""
    import csv
    import io
    import json

    videos = [
        {k: (int(r[k]) if k == "episode" else r[k]) for k in ("video", "episode", "suite")}
        for r in csv.DictReader(io.StringIO(header + rows))
        if r.get("episode")
    ]
    (tmp_path / EXPORT).write_text(json.dumps({"rollout": "r.h5", "rollout_md5": "0" * 32, "videos": videos}))
    return _sheet(tmp_path, rows, header)


def test_score_per_suite_and_overall(tmp_path):
    rows = (
        "a_0.mp4,3,libero_10,t,demo_1,x,yes\n"
        "a_1.mp4,4,libero_10,t,demo_2,x, No \n"
        'b_0.mp4,9,libero_goal,t,demo_0,"put it, there",Y\n'
    )
    assert score(_exported_as_written(tmp_path, rows)) == {
        "episodes": 3,
        "keyworld/object_accuracy": 0.666667,
        "keyworld/libero_10/object_accuracy": 0.5,
        "keyworld/libero_goal/object_accuracy": 1.0,
    }


@pytest.mark.parametrize(
    "rows, header, text",
    [
        (
            "a_0.mp4,3,libero_10,t,demo_1,x,maybe\n",
            HEADER,
            "line 2 (episode 3, libero_10, a_0.mp4): correct_object='maybe'; expected yes or no",
        ),
        (
            "a_0.mp4,3,libero_10,t,demo_1,x,yes\na_1.mp4,4,libero_10,t,demo_2,x,\n",
            HEADER,
            "line 3 (episode 4, libero_10, a_1.mp4): correct_object is empty",
        ),
        ("a_0.mp4,3,libero_10,t,demo_1,x\n", HEADER.replace(",correct_object", ""), "column 'correct_object' missing"),
        ("", HEADER, "no rows"),
    ],
)
def test_a_bad_sheet_names_the_line_and_column(tmp_path, rows, header, text):
    with pytest.raises(InputError, match=text.replace("(", r"\(").replace(")", r"\)")):
        score(_exported_as_written(tmp_path, rows, header))


def test_a_missing_sheet(tmp_path):
    with pytest.raises(InputError, match="not found"):
        score(tmp_path / "labels.csv")


def test_answers_for_another_rollout_or_a_mistyped_one_are_refused(tmp_path):
    import json

    from kw.io import file_digest

    labels = _exported_as_written(tmp_path, "a_0.mp4,3,libero_10,t,demo_1,x,yes\n")
    rollout = tmp_path / "rollout.h5"
    rollout.write_bytes(b"the rollout the videos came from")
    record = json.loads((tmp_path / EXPORT).read_text())
    (tmp_path / EXPORT).write_text(json.dumps({**record, "rollout_md5": file_digest(rollout)}))
    check_rollout(labels, rollout)  # the same: fine
    rollout.write_bytes(b"a rerun")
    with pytest.raises(InputError, match="exported from another rollout"):
        check_rollout(labels, rollout)
    with pytest.raises(InputError, match="rollout.h6: rollout file not found, so the videos cannot be checked"):
        check_rollout(labels, tmp_path / "rollout.h6")  # a typo is not a skipped check


def _exported(tmp_path, rows: str):
    import json

    videos = [
        {"video": "a_0.mp4", "episode": 3, "suite": "libero_10"},
        {"video": "a_1.mp4", "episode": 4, "suite": "libero_10"},
        {"video": "b_0.mp4", "episode": 9, "suite": "libero_goal"},
    ]
    (tmp_path / EXPORT).write_text(json.dumps({"rollout": "r.h5", "rollout_md5": "0" * 32, "videos": videos}))
    return _sheet(tmp_path, rows)


ALL = "a_0.mp4,3,libero_10,t,d,x,yes\na_1.mp4,4,libero_10,t,d,x,no\nb_0.mp4,9,libero_goal,t,d,x,yes\n"


@pytest.mark.parametrize(
    "rows, text",
    [
        (ALL.splitlines(keepends=True)[0], "2 of the 3 exported videos have no row (first: a_1.mp4)"),
        (ALL + "a_0.mp4,3,libero_10,t,d,x,no\n", "line 5: video 'a_0.mp4' again (first on line 2); one row per video"),
        (
            ALL + "c_0.mp4,12,libero_object,t,d,x,yes\n",
            "line 5: video 'c_0.mp4' was not exported (export.json lists 3)",
        ),
        (
            ALL.replace("a_1.mp4,4,", "a_1.mp4,5,"),
            "line 3: a_1.mp4 was exported as episode 4 of libero_10, not episode 5",
        ),
    ],
)
def test_only_the_exported_videos_once_each_are_scored(tmp_path, rows, text):
    with pytest.raises(InputError, match=text.replace("(", r"\(").replace(")", r"\)")):
        score(_exported(tmp_path, rows))


def test_the_whole_exported_sheet_scores(tmp_path):
    assert score(_exported(tmp_path, ALL))["episodes"] == 3


@pytest.mark.parametrize(
    "damage, text",
    [
        ("removed", "export.json: missing beside labels.csv"),
        ("emptied", "export.json: lists no exported video"),
        ("/dev/null", "export.json: not a regular file"),
        ("old record", "export.json: not an export record"),  # no list of videos to check the rows against
    ],
)
def test_a_sheet_without_its_export_record_is_not_scored(tmp_path, damage, text):
    import json

    labels = _exported(tmp_path, ALL.splitlines(keepends=True)[0])  # one answered row of three exported
    record = tmp_path / EXPORT
    if damage == "removed":
        record.unlink()
    elif damage == "emptied":
        record.write_text(json.dumps({**json.loads(record.read_text()), "videos": []}))
    elif damage == "/dev/null":
        record.unlink()
        record.symlink_to("/dev/null")
    else:
        record.write_text(json.dumps({"rollout": "r.h5", "rollout_md5": "0" * 32}))
    with pytest.raises(InputError, match=text):
        score(labels)


def test_scores_are_not_written_over_the_labels(tmp_path):
    from kw.report.manual_check import write_scores

    labels = _sheet(tmp_path, "a_0.mp4,3,libero_10,t,d,x,yes\n")
    with pytest.raises(InputError, match="is the labels file itself"):
        write_scores(labels, labels)
    assert labels.read_text().endswith(",yes\n")


def _real_export(tmp_path, suites):
    import h5py
    import numpy as np

    from kw.data.prepared_split import PreparedEpisode, PreparedWriter
    from kw.report.manual_check import export

    frames, size = 9, 16
    videos = np.random.default_rng(0).integers(0, 255, (len(suites), frames, size, size, 3), dtype=np.uint8)
    with PreparedWriter(tmp_path / "eval.h5", frames, size, size, {"ee_pos": 3}, fps=16) as writer:
        for e, suite in enumerate(suites):
            writer.append(
                PreparedEpisode(
                    videos[e],
                    {"ee_pos": np.zeros((frames, 3))},
                    np.arange(frames),
                    f"task {e}",
                    suite,
                    f"t{e}",
                    "x.hdf5",
                    f"demo_{e}",
                    frames,
                    frames,
                )
            )
    with h5py.File(tmp_path / "rollout.h5", "w") as f:
        f["episode"], f["keyworld"] = np.arange(len(suites)), videos[:, ::-1]
        f["gaps"] = np.tile([4, 4], (len(suites), 1))
    return export(tmp_path / "eval.h5", tmp_path / "rollout.h5", tmp_path / "mc", per_suite=1, scale=2)


def test_export_writes_a_playable_video_and_an_empty_sheet_per_episode(tmp_path):
    import imageio_ffmpeg
    import pandas as pd

    table = _real_export(tmp_path, ["libero_10", "libero_goal", "libero_10"])
    assert list(table["video"]) == ["libero_10_0.mp4", "libero_goal_0.mp4"] and set(table["correct_object"]) == {""}
    sheet = pd.read_csv(tmp_path / "mc" / "labels.csv", keep_default_na=False)
    assert list(sheet["video"]) == list(table["video"]) and list(sheet["episode"]) == [0, 1]
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "mc" / "libero_10_0.mp4"))
    meta = next(reader)
    assert meta["codec"] == "h264" and sum(1 for _ in reader) == 9
    assert meta["size"][0] == 2 * 16 * 2  # ground truth | KeyWorld, each enlarged twice


@pytest.mark.parametrize(
    "suites, printed",
    [
        (
            ["libero_10", "libero_goal"],
            "object accuracy by hand: held-out suites 0.500 over 2 episodes, libero_10 1.000, libero_goal 0.000",
        ),
        (["libero_90_heldin"], "object accuracy by hand: libero_90_heldin 1.000"),  # no held-out suite: no overall
    ],
)
def test_kw_manual_check_score_prints_what_was_scored(tmp_path, monkeypatch, capsys, suites, printed):
    import pandas as pd

    from kw.tools.cli import main

    _real_export(tmp_path, suites)
    sheet = pd.read_csv(tmp_path / "mc" / "labels.csv", keep_default_na=False)
    sheet["correct_object"] = ["yes", "no"][: len(sheet)]
    sheet.to_csv(tmp_path / "mc" / "labels.csv", index=False)
    (tmp_path / "rollout").mkdir()
    (tmp_path / "rollout.h5").rename(tmp_path / "rollout" / "rollout.h5")
    monkeypatch.chdir(tmp_path)
    assert main(["manual-check", "score", "mc/labels.csv", "--rollout", "rollout", "--output", "scores.json"]) == 0
    assert capsys.readouterr().out.strip() == f"scores.json: {printed}"


def test_scores_are_not_written_over_the_exports_own_files(tmp_path):
    from kw.report.manual_check import EXPORT, write_scores

    table = _real_export(tmp_path, ["libero_10", "libero_goal"])
    folder = tmp_path / "mc"
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    for name in (EXPORT, table["video"].iloc[0]):
        with pytest.raises(InputError, match="is one of the export's own files"):
            write_scores(folder / "labels.csv", folder / name)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_export_refuses_a_truncated_rollout_a_training_split_and_a_huge_scale(tmp_path):
    from kw.report.manual_check import export

    _real_export(tmp_path, ["libero_10", "libero_goal", "libero_90_heldin"])  # eval.h5 (3 episodes), rollout.h5
    with pytest.raises(InputError, match=r"--scale=100000: must be in \[1, 8\]"):
        export(tmp_path / "eval.h5", tmp_path / "rollout.h5", tmp_path / "a", scale=100000)
    small = tmp_path / "small.h5"  # a split with fewer episodes than the rollout names: the training split, say
    _one_episode_split(small)
    with pytest.raises(InputError, match="holds 1 episodes, but .* rolled out episode 2: pass the evaluation split"):
        export(small, tmp_path / "rollout.h5", tmp_path / "b")
    cut = tmp_path / "cut.h5"
    cut.write_bytes((tmp_path / "rollout.h5").read_bytes()[:200])
    with pytest.raises(InputError, match="cut.h5: rollout file is not a readable HDF5 file"):
        export(tmp_path / "eval.h5", cut, tmp_path / "c")
    assert not any((tmp_path / n).exists() for n in "abc")


def _one_episode_split(path):
    import numpy as np

    from kw.data.prepared_split import PreparedEpisode, PreparedWriter

    with PreparedWriter(path, 9, 16, 16, {"ee_pos": 3}, fps=16) as writer:
        writer.append(
            PreparedEpisode(
                np.zeros((9, 16, 16, 3), np.uint8),
                {"ee_pos": np.zeros((9, 3))},
                np.arange(9),
                "task",
                "libero_90",
                "t",
                "x.hdf5",
                "demo_0",
                9,
                9,
            )
        )
