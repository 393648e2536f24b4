"""The automated object-level judge on constructed videos: right object, wrong object, no motion; anchored to the
given first frame, so a video of another arrangement or a colour painted onto the destination earns nothing."""

import numpy as np
from hypothesis import given, settings, strategies as st

from kw.evaluation.judge import colour_masks, judge

COLOURS = {"red_cube": (220, 30, 30), "blue_cube": (40, 70, 230), "green_cube": (40, 180, 60)}
START = {"red_cube": (10, 40), "blue_cube": (30, 40), "green_cube": (50, 40)}
PLATE = np.array([32.0, 12.0])


def _video(moves: dict, frames: int = 20, size: int = 64, start: dict = START) -> np.ndarray:
    """White table, 4x4 cubes from ``start``; ``moves[name]`` is where that cube ends (linear motion)."""
    video = np.full((frames, size, size, 3), 245, np.uint8)
    for t in range(frames):
        s = t / (frames - 1)
        for name, (u, v) in start.items():
            end = np.array(moves.get(name, (u, v)), float)
            cu, cv = np.round((1 - s) * np.array([u, v]) + s * end).astype(int)
            video[t, cv - 2 : cv + 2, cu - 2 : cu + 2] = COLOURS[name]
    return video


def _judge(video, targets=("red_cube",), dests=(PLATE,), given=None):
    """The verdict on ``video`` for the scene of ``START``; ``given``: the first frame the video was conditioned
    on (default: the true scene's, ``_video({})[0]``)."""
    names = list(START)
    given = _video({})[0] if given is None else given
    return judge(video, names, np.array([START[n] for n in names], float), list(targets), np.array(dests), given)


def test_right_object_moved_to_the_destination():
    v = _judge(_video({"red_cube": tuple(PLATE)}))
    assert v.moved == ["red_cube"] and v.correct and v.placed
    assert v.displacement["red_cube"] > 20 and v.displacement["blue_cube"] < 1


def test_right_object_moved_elsewhere_is_correct_but_not_placed():
    v = _judge(_video({"red_cube": (10, 15)}))
    assert v.correct and not v.placed


def test_wrong_object_moved():
    v = _judge(_video({"blue_cube": tuple(PLATE)}))
    assert v.moved == ["blue_cube"] and not v.correct and not v.placed


def test_no_motion():
    v = _judge(_video({}))
    assert v.moved == [] and not v.correct


def test_a_video_of_another_arrangement_is_not_credited():
    """Retrieval's failure: a training episode of another layout moves a red cube onto a plate, from a place where
    the given scene has none; it moves nothing that stands in the given scene."""
    other = {"red_cube": (50, 55), "blue_cube": (10, 55), "green_cube": (30, 55)}
    video = _video({"red_cube": tuple(PLATE)}, start=other)
    v = _judge(video)
    assert v.moved == [] and not v.correct and not v.placed
    same_scene_start = video.copy()
    same_scene_start[0] = _video({})[0]  # even with the given frame pasted as its frame 0
    assert not _judge(same_scene_start).correct
    names = list(START)  # judged against the scene it did start from, it is right
    assert judge(video, names, np.array([other[n] for n in names], float), ["red_cube"], PLATE[None], video[0]).placed


def test_a_colour_painted_onto_the_destination_is_not_motion():
    """The generator's failure: the red cube stays where it stands and a red blur appears on the plate."""
    video = _video({})
    for t in range(10, 20):
        u, v = PLATE.astype(int)
        video[t, v - 3 : v + 3, u - 3 : u + 3] = (200, 60, 60)  # a larger, softer red patch at the destination
    v = _judge(video)
    assert v.moved == [] and not v.correct and not v.placed
    assert v.displacement["red_cube"] == 0.0


def test_a_target_stacked_on_another_cube_moves_only_itself():
    """Stacking: red ends on the blue cube, hiding part of it; blue has not left its place."""
    video = _video({"red_cube": (30, 38)})
    v = _judge(video, dests=(np.array([30.0, 38.0]),))
    assert v.moved == ["red_cube"] and v.correct and v.placed


def test_a_cube_hidden_at_its_place_has_not_moved_and_a_carried_one_ends_where_last_seen():
    hidden = _video({})
    hidden[2:, 36:44, 6:14] = (90, 90, 90)  # the grey arm over the red cube from frame 2 on: it is never seen moving
    v = _judge(hidden)
    assert v.moved == [] and v.displacement["red_cube"] == 0.0
    carried = _video({"red_cube": tuple(PLATE)})
    carried[12:] = _video({})[12:]  # seen on its way until frame 11, then hidden in the gripper
    u, v0 = START["red_cube"]
    carried[12:, v0 - 2 : v0 + 2, u - 2 : u + 2] = 245  # ... and gone from its place
    v = _judge(carried)
    assert v.moved == ["red_cube"] and v.correct and not v.placed  # last seen half-way to the plate
    assert 10 < v.displacement["red_cube"] < 25


def test_two_step_tasks_need_both_targets_moved():
    both = _video({"red_cube": tuple(PLATE), "green_cube": (50, 12)})
    assert _judge(both, ("red_cube", "green_cube"), (PLATE, (50, 12))).placed
    one = _video({"red_cube": tuple(PLATE)})
    assert not _judge(one, ("red_cube", "green_cube"), (PLATE, (50, 12))).correct
    assert not _judge(both).correct  # an extra object moved


def test_a_frame_where_every_cube_is_hidden_leaves_the_verdict_to_the_frames_before():
    video = _video({"red_cube": tuple(PLATE)})
    video[-1, :, :] = 245  # last frame: every cube hidden -> the last frame where it was seen counts
    assert _judge(video).placed


def test_colour_masks_count_each_cube_alone():
    video = _video({})
    masks = colour_masks(video, np.array(list(COLOURS.values()), float))
    assert masks.shape == (20, 64, 64, 3)
    assert (masks.sum(axis=(1, 2)) == 16).all()  # a 4x4 cube of each colour in every frame, the table in none
    assert not (masks.sum(axis=-1) > 1).any()  # a pixel belongs to one cube at most


def _masks_by_reductions(video: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """colour_masks as first written, with numpy's reductions over the channel and colour axes (slow)."""
    from kw.evaluation.judge import CHROMA_TOLERANCE, MIN_SATURATION, chromaticity

    pixels = video.astype(np.float64)
    saturation = (pixels.max(-1) - pixels.min(-1)) / np.maximum(pixels.max(-1), 1e-6)
    dist = np.linalg.norm(chromaticity(pixels)[:, :, :, None, :] - chromaticity(colours)[None, None, None], axis=-1)
    close = (dist.min(axis=-1) < CHROMA_TOLERANCE) & (saturation > MIN_SATURATION)
    return close[..., None] & (dist.argmin(axis=-1)[..., None] == np.arange(len(colours)))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), colours=st.integers(1, 5), frames=st.integers(1, 4), tie=st.booleans())
def test_colour_masks_equal_the_reduction_form_bit_for_bit(seed, colours, frames, tie):
    """Random pixels (with exact greys and a colour given twice, to exercise the ties) against the formulation
    with reductions over the tiny axes: the same masks, the first colour winning a tie."""
    rng = np.random.default_rng(seed)
    video = rng.integers(0, 256, (frames, 16, 16, 3), dtype=np.uint8)
    video[:, :2] = rng.integers(0, 256, (frames, 2, 16, 1), dtype=np.uint8)  # greys, black included
    refs = rng.uniform(0, 255, (colours, 3))
    if tie and colours > 1:
        refs[-1] = refs[0]
    video[:, -1, :] = np.round(refs[0]).astype(np.uint8)  # pixels at a reference exactly
    assert np.array_equal(colour_masks(video, refs), _masks_by_reductions(video, refs))


def test_the_at_start_share_decides_whether_a_softly_drawn_cube_counts():
    """A generator's cube drawn softer than the render (here 2x2 of its 4x4 pixels after frame 0) moved to the
    plate: the judge's share of the given frame's pixels (half) rejects it; a quarter credits it, and still credits
    neither a video of another arrangement nor a colour painted onto the destination."""
    video = _video({"red_cube": tuple(PLATE)})
    for t in range(1, len(video)):  # keep the 2x2 core of each 4x4 cube: a quarter of its pixels
        soft = np.full_like(video[t], 245)
        for name in START:
            rows, cols = np.nonzero(np.all(video[t] == COLOURS[name], axis=-1))
            soft[rows.min() + 1 : rows.min() + 3, cols.min() + 1 : cols.min() + 3] = COLOURS[name]
        video[t] = soft
    names = list(START)
    args = (names, np.array([START[n] for n in names], float), ["red_cube"], np.array([PLATE]), _video({})[0])
    assert not judge(video, *args).correct
    assert judge(video, *args, visible_share=0.25).placed
    other = {"red_cube": (50, 55), "blue_cube": (10, 55), "green_cube": (30, 55)}
    assert not judge(_video({"red_cube": tuple(PLATE)}, start=other), *args, visible_share=0.25).correct
    painted = _video({})
    painted[len(painted) // 2 :, 10:14, 30:34] = COLOURS["red_cube"]  # red on the plate, the cube still in place
    assert not judge(painted, *args, visible_share=0.25).correct


def test_a_cube_that_vanishes_here_and_appears_there_is_moved_but_not_carried():
    """The generator's one-step failure: the named cube fades at its place and its colour appears on the plate,
    with nothing in between. The judge calls it moved (it left, and is seen elsewhere), never carried; a cube moved
    along the way is both."""
    names = list(START)
    args = (names, np.array([START[n] for n in names], float), ["red_cube"], np.array([PLATE]), _video({})[0])
    carried = judge(_video({"red_cube": tuple(PLATE)}), *args)
    assert carried.correct and carried.carried
    teleported = _video({})
    half = len(teleported) // 2
    teleported[half:] = _video({"red_cube": tuple(PLATE)})[-1]  # the end state from the middle on
    verdict = judge(teleported, *args)
    assert verdict.correct and verdict.placed and not verdict.carried
