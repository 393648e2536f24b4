"""Training samples drawn from prepared episodes and their key frames."""

import numpy as np
import pytest
import torch

from kw.data.prepared_split import PreparedDataset
from kw.keyframes.selection import read_keyframes
from kw.errors import InputError
from kw.training.samples import GapPairs, InterpolationTriplets, KeyframeClips, mirrored, sided_instructions
from kw.visual.tensors import to_uint8


def test_gap_pairs_are_consecutive_key_frames(keyframed):
    train = keyframed["prepared"] / "train.h5"
    pairs = GapPairs(train, keyframed["keyframes"] / "train.h5")
    idx = read_keyframes(keyframed["keyframes"] / "train.h5").indices
    assert len(pairs) == idx.shape[0] * (idx.shape[1] - 1)
    with PreparedDataset(train) as ds:
        ep = ds[1]
    sample = pairs[1 * (idx.shape[1] - 1) + 2]  # episode 1, third pair
    i, j = idx[1, 2], idx[1, 3]
    assert float(sample["gap"]) == j - i
    assert np.array_equal(to_uint8(sample["first"]), ep.frames[i])
    assert np.array_equal(to_uint8(sample["second"]), ep.frames[j])


def test_interpolation_triplets_draw_a_true_in_between_frame(keyframed):
    triplets = InterpolationTriplets(keyframed["prepared"] / "train.h5", keyframed["keyframes"] / "train.h5")
    torch.manual_seed(0)
    a = triplets[0]
    torch.manual_seed(0)
    b = triplets[0]
    assert torch.equal(a["middle"], b["middle"]) and 0 < float(a["t"]) < 1
    episode, p = triplets.pairs[0]
    i, j = triplets.indices[episode, p], triplets.indices[episode, p + 1]
    frames = triplets.reader.frames(int(episode))
    m = i + round(float(a["t"]) * (j - i))
    assert np.array_equal(to_uint8(a["middle"]), frames[m])


def test_mirrored_clips_follow_the_clips_reversed_in_width(keyframed):
    clips = KeyframeClips(keyframed["prepared"] / "train.h5", keyframed["keyframes"] / "train.h5")
    both = mirrored(clips, "train.h5", "train_generator.model.mirror_augment")
    n = len(clips)
    assert len(both) == 2 * n and both.instructions == list(clips.instructions) * 2
    assert np.array_equal(both[1], clips[1])
    flipped = both[n + 1]
    assert flipped.shape == clips[1].shape and flipped.flags["C_CONTIGUOUS"]
    assert np.array_equal(flipped[:, :, 0], clips[1][:, :, -1])  # the first column is the last one
    assert np.array_equal(flipped[:, :, ::-1], clips[1])


def test_a_mirror_is_refused_where_an_instruction_names_a_side():
    assert sided_instructions(
        [
            "put the bowl on the left plate",
            "pick up the red cube",
            "Turn right.",
            "put it in the leftmost bin",
            "a bright red cube",
        ]
    ) == ["Turn right.", "put it in the leftmost bin", "put the bowl on the left plate"]

    class Clips:
        instructions = ["pick up the red cube", "put the bowl on the left plate"]

    with pytest.raises(
        InputError,
        match=r"^train.h5: train_generator.model.mirror_augment: instruction "
        r"'put the bowl on the left plate' names a side",
    ):
        mirrored(Clips(), "train.h5", "train_generator.model.mirror_augment")
