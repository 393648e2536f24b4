"""The reference rows: retrieval picks the instruction first and the first frame second; task_mean averages a seen
task's key frames at their mean positions and is undefined for an unseen one."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kw.rollout.references import TrainingMemory, mean_positions, nearest_episode, pooled, thumbnail


def test_nearest_episode_takes_the_instruction_before_the_frame():
    text = pooled(np.array([[[1.0, 0.0]], [[1.0, 0.0]], [[0.0, 1.0]]]))
    frames = np.stack([np.full((4, 4, 3), v, np.float32) for v in (0.9, 0.5, 0.1)])
    query_frame = np.full((4, 4, 3), 0.1, np.float32)  # identical to episode 2's frame, whose instruction differs
    assert nearest_episode(pooled(np.array([[[2.0, 0.1]]]))[0], query_frame, text, frames) == 1
    assert nearest_episode(pooled(np.array([[[0.0, 3.0]]]))[0], query_frame, text, frames) == 2


def test_mean_positions_literal():
    positions = np.array([[0, 10, 30, 80], [0, 20, 40, 80]])
    np.testing.assert_array_equal(mean_positions(positions, 81), [0, 15, 35, 80])


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 12), st.integers(1, 6), st.integers(0, 2**31))
def test_mean_positions_are_valid_key_frame_positions(k, m, seed):
    frames = 81
    rng = np.random.default_rng(seed)
    rows = [
        np.concatenate([[0], np.sort(rng.choice(np.arange(1, frames - 1), k - 2, replace=False)), [frames - 1]])
        for _ in range(m)
    ]
    out = mean_positions(np.array(rows), frames)
    assert out.shape == (k,) and out[0] == 0 and out[-1] == frames - 1 and (np.diff(out) >= 1).all()


class FakeSplit:
    """Five training episodes, episode i's frames all equal to 10 * (i + 1) (first frame i): two tasks, and the
    second task's instruction again in another layout (episode 4)."""

    columns = {
        "instruction": ["lift red", "lift red", "stack blue", "stack blue", "stack blue"],
        "task": ["S0_lift_red", "S0_lift_red", "S0_stack_blue", "S0_stack_blue", "S1_stack_blue"],
    }

    def __len__(self):
        return 5

    def column(self, name):
        return self.columns[name]

    def frames(self, i):
        video = np.full((9, 8, 8, 3), 10 * (i + 1), np.uint8)
        video[0] = i
        return video


def embed(prompts):
    vocabulary = {"lift red": [1.0, 0.0], "stack blue": [0.0, 1.0], "lift blue": [0.6, 0.8]}
    return np.array([[vocabulary[p]] for p in prompts])


@pytest.fixture
def memory():
    keys = np.array([[0, 2, 8], [0, 4, 8], [0, 6, 8], [0, 2, 8], [0, 3, 8]])
    return TrainingMemory(FakeSplit(), keys, embed)


def test_retrieval_returns_the_episodes_own_key_frames(memory):
    first = np.full((8, 8, 3), 1, np.uint8)
    j, ref = memory.retrieval("lift red", first)
    assert j == 1 and ref.positions.tolist() == [0, 4, 8]
    assert ref.keyframes[0].max() == 1 and (ref.keyframes[1:] == 20).all()
    j, _ = memory.retrieval("lift blue", first)  # unseen: the nearest instruction's episodes ("stack blue")
    assert j == 2


def test_task_mean_is_the_mean_of_the_task_and_none_when_unseen(memory):
    ref = memory.task_mean("S0_stack_blue", 9)  # not episode 4: the same instruction in another layout
    assert ref.positions.tolist() == [0, 4, 8]
    # (30 + 40) / 2; (2 + 3) / 2 rounds to even
    assert (ref.keyframes[1:] == 35).all() and (ref.keyframes[0] == 2).all()
    assert memory.task_mean("S2_stack_blue", 9) is None


def test_thumbnail_shape_and_range():
    out = thumbnail(np.full((64, 48, 3), 255, np.uint8))
    assert out.shape == (32, 32, 3) and out.dtype == np.float32 and np.allclose(out, 1.0)
