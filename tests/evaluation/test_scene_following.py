"""Scene-following counts a pair of same-instruction episodes only when both videos moved the right cube."""

import pandas as pd

from kw.evaluation.scene_following import instruction_pairs, scene_following


def _table():
    return pd.DataFrame(
        {
            "episode": range(7),
            "suite": ["s_heldin"] * 5 + ["libero_10"] * 2,
            "instruction": ["red", "red", "red", "blue", "blue", "red", "red"],
            "keyworld/object_accuracy": [1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0],
            "task_mean/object_accuracy": [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0],
        }
    )


def test_pairs_take_each_episode_with_the_next_of_its_instruction():
    assert instruction_pairs(_table(), "s_heldin") == [(3, 4), (0, 1), (1, 2), (2, 0)]
    assert instruction_pairs(_table(), "nowhere") == []


def test_a_pair_counts_only_when_both_scenes_were_followed():
    shares = scene_following(_table(), "s_heldin", ["keyworld", "task_mean", "retrieval"])
    # keyworld: (3,4) both, (0,1) both, (1,2) no, (2,0) no; task_mean: none of the four
    assert shares == {"pairs": 4, "keyworld": 0.5, "task_mean": 0.0}
