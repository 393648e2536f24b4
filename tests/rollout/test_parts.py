"""Rollout part files: batches appended per process merge into one file in episode order, one episode at a time."""

import h5py
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kw.rollout.parts import PartWriter, merge_parts


def batch(episodes, frames=3):
    e = np.asarray(episodes, np.int64)
    video = (e[:, None, None, None, None] + np.zeros((len(e), frames, 4, 4, 3))).astype(np.uint8)
    return {"episode": e, "keyworld": video, "gaps": np.stack([e, e + 1], axis=1), "time_total": e * 0.5}


@given(order=st.permutations(list(range(9))), split=st.integers(0, 9), size=st.integers(1, 4))
@settings(max_examples=25, deadline=None)
def test_any_split_of_episodes_merges_to_the_same_sorted_file(tmp_path_factory, order, split, size):
    tmp = tmp_path_factory.mktemp("parts")
    shares = [order[:split], order[split:]]
    parts = []
    for rank, share in enumerate(shares):
        parts.append(tmp / f"part-{rank}.h5")
        with PartWriter(parts[-1]) as w:
            for i in range(0, len(share), size):
                w.append(batch(share[i : i + size]))
    assert merge_parts(parts, tmp / "rollout.h5") == 9
    with h5py.File(tmp / "rollout.h5") as f:
        assert f["episode"][()].tolist() == list(range(9))
        assert f["keyworld"][:, 0, 0, 0, 0].tolist() == list(range(9))
        assert f["keyworld"].chunks == (1, 3, 4, 4, 3) and f["keyworld"].compression == "gzip"
        assert f["gaps"][()].tolist() == [[e, e + 1] for e in range(9)]
        np.testing.assert_array_equal(f["time_total"][()], np.arange(9) * 0.5)


def test_a_batch_whose_arrays_disagree_is_refused_and_no_episodes_is_an_error(tmp_path):
    with PartWriter(tmp_path / "p.h5") as w:
        bad = batch([0, 1])
        bad["gaps"] = bad["gaps"][:1]
        with pytest.raises(ValueError, match="disagree"):
            w.append(bad)
    with PartWriter(tmp_path / "empty.h5"):
        pass
    with pytest.raises(ValueError, match="no rolled-out episodes"):
        merge_parts([tmp_path / "empty.h5"], tmp_path / "out.h5")
