"""Reading a person's answers back: kw.report.manual_check.score (the export runs end to end in
tests/e2e/test_libero_source.py)."""

import pytest

from kw.errors import InputError
from kw.report.manual_check import EXPORT, check_rollout, score

HEADER = "video,episode,suite,task,demo,instruction,correct_object\n"


def _sheet(tmp_path, rows: str, header: str = HEADER):
    path = tmp_path / "labels.csv"
    path.write_text(header + rows)
    return path


def test_score_per_suite_and_overall(tmp_path):
    rows = ("a_0.mp4,3,libero_10,t,demo_1,x,yes\n" "a_1.mp4,4,libero_10,t,demo_2,x, No \n"
            "b_0.mp4,9,libero_goal,t,demo_0,\"put it, there\",Y\n")
    assert score(_sheet(tmp_path, rows)) == {"episodes": 3, "keyworld/object_accuracy": 0.666667,
                                             "keyworld/libero_10/object_accuracy": 0.5,
                                             "keyworld/libero_goal/object_accuracy": 1.0}


@pytest.mark.parametrize("rows, header, text", [
    ("a_0.mp4,3,libero_10,t,demo_1,x,maybe\n", HEADER,
     "line 2 (episode 3, libero_10, a_0.mp4): correct_object='maybe'; expected yes or no"),
    ("a_0.mp4,3,libero_10,t,demo_1,x,yes\na_1.mp4,4,libero_10,t,demo_2,x,\n", HEADER,
     "line 3 (episode 4, libero_10, a_1.mp4): correct_object is empty"),
    ("a_0.mp4,3,libero_10,t,demo_1,x\n", HEADER.replace(",correct_object", ""), "column 'correct_object' missing"),
    ("", HEADER, "no rows"),
])
def test_a_bad_sheet_names_the_line_and_column(tmp_path, rows, header, text):
    with pytest.raises(InputError, match=text.replace("(", r"\(").replace(")", r"\)")):
        score(_sheet(tmp_path, rows, header))


def test_a_missing_sheet(tmp_path):
    with pytest.raises(InputError, match="not found"):
        score(tmp_path / "labels.csv")


def test_answers_for_another_rollout_are_refused(tmp_path):
    import json

    from kw.io import file_digest

    labels = _sheet(tmp_path, "a_0.mp4,3,libero_10,t,demo_1,x,yes\n")
    rollout = tmp_path / "rollout.h5"
    rollout.write_bytes(b"the rollout the videos came from")
    (tmp_path / EXPORT).write_text(json.dumps({"rollout": str(rollout), "rollout_md5": file_digest(rollout)}))
    check_rollout(labels, rollout)  # the same: fine
    rollout.write_bytes(b"a rerun")
    with pytest.raises(InputError, match="exported from another rollout"):
        check_rollout(labels, rollout)
