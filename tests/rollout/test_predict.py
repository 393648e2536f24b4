"""kw predict's image handling: any size is centre-cropped to the model's aspect and resized, never stretched."""

import numpy as np
import pytest

from kw.errors import InputError
from kw.rollout.predict import fit_image, model_dirs, read_image


def test_a_wide_image_is_cropped_to_its_centre_square_then_resized():
    image = np.zeros((100, 200, 3), np.uint8)
    image[:, :50] = (255, 0, 0)  # left and right bands fall outside the centred 100 x 100 window
    image[:, 150:] = (0, 0, 255)
    image[:, 50:150] = (0, 200, 0)
    out = fit_image(image, 64, 64)
    assert out.shape == (64, 64, 3)
    np.testing.assert_array_equal(out, np.broadcast_to(np.array([0, 200, 0], np.uint8), (64, 64, 3)))


def test_a_tall_image_keeps_its_middle_rows_and_small_images_are_enlarged():
    image = np.zeros((40, 10, 3), np.uint8)
    image[15:25] = 255  # the centred 10 x 10 window is white
    np.testing.assert_array_equal(fit_image(image, 32, 32), 255)
    assert fit_image(np.zeros((30, 60, 3), np.uint8), 16, 32).shape == (16, 32, 3)  # aspect 1:2 kept whole


def test_missing_and_unreadable_images_and_models_are_named(tmp_path):
    with pytest.raises(InputError, match="frame.png: image not found"):
        read_image(tmp_path / "frame.png")
    (tmp_path / "notes.png").write_text("not an image")
    with pytest.raises(InputError, match="notes.png: not an image"):
        read_image(tmp_path / "notes.png")
    with pytest.raises(InputError, match="no trained models"):
        model_dirs(tmp_path / "models")
