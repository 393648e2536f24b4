import hashlib

import numpy as np
import pytest

from kw.data.config import PrepareConfig
from kw.data.prepare import prepare_dataset
from kw.data.prepared_split import PreparedDataset
from kw.errors import InputError
from kw.io import read_json
from kw.keyframes.config import KeyframesConfig
from kw.keyframes.select import build_keyframes, normalisation
from kw.keyframes.selection import read_keyframes


@pytest.fixture(scope="module")
def prepared(procedural_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("prep") / "prepared"
    prepare_dataset(procedural_root, out, PrepareConfig(height=32, width=32))
    return out


def test_exact_budgets_for_both_splits(prepared, tmp_path):
    for ratio, k in ((0.1, 9), (0.2, 17), (0.4, 33), (1.0, 81)):
        meta = build_keyframes(prepared, tmp_path / str(ratio), KeyframesConfig(), ratio)
        assert meta["k"] == k
        for split in ("train", "eval"):
            sel = read_keyframes(tmp_path / str(ratio) / f"{split}.h5")
            assert sel.indices.shape[1] == k and (sel.indices[:, 0] == 0).all() and (sel.indices[:, -1] == 80).all()
            assert (np.diff(sel.indices, axis=1) > 0).all()
            assert meta["splits"][split]["mean_gap"] == pytest.approx(80 / (k - 1))
    assert (read_keyframes(tmp_path / "1.0" / "train.h5").indices == np.arange(81)).all()


def test_rdp_differs_from_uniform_and_follows_the_gripper(prepared, tmp_path):
    build_keyframes(prepared, tmp_path / "rdp", KeyframesConfig(), 0.2)
    build_keyframes(prepared, tmp_path / "uni", KeyframesConfig(selection="uniform"), 0.2)
    rdp, uni = (read_keyframes(tmp_path / n / "train.h5") for n in ("rdp", "uni"))
    assert (uni.indices == uni.indices[0]).all() and np.isnan(uni.eps).all()
    assert not (rdp.indices == uni.indices[0]).all(axis=1).any()
    assert (rdp.method, uni.method) == ("rdp", "uniform")  # read back from the file
    assert rdp.known_gaps() is None  # RDP's gaps depend on the episode: the rollout predicts them
    assert uni.known_gaps().tolist() == [5] * 16  # Uniform's are fixed: the rollout needs no gap estimator
    with PreparedDataset(prepared / "train.h5") as ds:
        grip = ds.states("gripper_states")[:, :, 0]
    # The frame where the fingers start to close (a grasp) is a key frame (or next to one) in every episode.
    for e in range(len(grip)):
        start = int(np.flatnonzero(np.diff(grip[e]) < -1e-6)[0])
        assert np.abs(rdp.indices[e] - start).min() <= 1


def test_normalisation_uses_train_statistics(prepared, tmp_path):
    meta = build_keyframes(prepared, tmp_path / "k", KeyframesConfig(), 0.2)
    with PreparedDataset(prepared / "train.h5") as ds:
        mean, std = normalisation(ds.state_vectors(["ee_pos", "joint_states", "gripper_states"]))
    np.testing.assert_allclose(meta["normalisation"]["mean"], mean)
    np.testing.assert_allclose(meta["normalisation"]["std"], std)
    # the paper's state vector (section 3.2) by default: end-effector position and joint angles, plus the gripper
    assert read_json(tmp_path / "k" / "meta.json")["params"]["state_keys"] == [
        "ee_pos",
        "joint_states",
        "gripper_states",
    ]


def test_deterministic_bytes(prepared, tmp_path):
    for name in ("a", "b"):
        build_keyframes(prepared, tmp_path / name, KeyframesConfig(), 0.2)
    digest = {n: hashlib.sha256((tmp_path / n / "train.h5").read_bytes()).hexdigest() for n in ("a", "b")}
    assert digest["a"] == digest["b"]


def test_bad_inputs(prepared, tmp_path):
    with pytest.raises(InputError, match=r"state_keys=\['ee_velocity'\]: unknown"):
        build_keyframes(prepared, tmp_path / "x", KeyframesConfig(state_keys=["ee_velocity"]), 0.2)
    with pytest.raises(InputError, match="no train.h5"):
        build_keyframes(tmp_path, tmp_path / "y", KeyframesConfig(), 0.2)
    with pytest.raises(InputError, match="frame_multiple=3"):
        build_keyframes(prepared, tmp_path / "z", KeyframesConfig(frame_multiple=3), 0.2)
    assert not (tmp_path / "x").exists() and not (tmp_path / "z").exists()


def test_chunked_selection_and_normalisation_equal_the_whole_split(prepared, monkeypatch):
    import kw.keyframes.select as kd
    from kw.data.prepared_split import PreparedDataset

    keys = ["ee_pos", "gripper_states"]
    with PreparedDataset(prepared / "train.h5") as ds:
        assert len(ds) > 3
        whole_mean, whole_std = kd.normalisation(ds.state_vectors(keys))
        whole = kd.select((ds.state_vectors(keys) - whole_mean) / whole_std, 9, "rdp")
        monkeypatch.setattr(kd, "STATE_CHUNK", 2)  # several chunks, the last one short
        mean, std = kd.split_normalisation(ds, keys)
        chunked = kd.select_split(ds, keys, mean, std, 9, "rdp")
    assert np.allclose(mean, whole_mean, rtol=1e-12) and np.allclose(std, whole_std, rtol=1e-12)
    assert np.array_equal(chunked.indices, whole.indices) and np.array_equal(chunked.exact, whole.exact)
