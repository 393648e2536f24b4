"""kw.visual.tensors: stored frames to the models' tensors and back, exactly."""

import numpy as np
import torch

from kw.visual.tensors import to_model, to_uint8


def test_image_conversion_round_trip():
    frames = np.random.default_rng(0).integers(0, 256, (2, 5, 4, 3), dtype=np.uint8)
    t = to_model(frames)
    assert t.shape == (2, 3, 5, 4) and t.min() >= -1 and t.max() <= 1
    assert np.array_equal(to_uint8(t), frames)


def test_out_of_range_values_are_clipped():
    assert to_uint8(torch.tensor([-3.0, 0.0, 5.0]).view(3, 1, 1).expand(3, 1, 1)).ravel().tolist() == [0, 128, 255]
