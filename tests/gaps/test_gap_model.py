"""Gap estimator: shapes, learning on a fixed batch, save/load round trip, and exact-81 gap normalisation."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from safetensors.torch import load_file, save_file

from kw.errors import InputError
from kw.gaps.model import GapEstimator, GapModelConfig, gap_loss, normalise_gaps

TINY = GapModelConfig(embedding_size=8, hidden_sizes=[8, 16], depths=[1, 1], head_width=32)


def _batch():
    g = torch.Generator().manual_seed(0)
    return {
        "first": torch.rand(6, 3, 32, 32, generator=g) * 2 - 1,
        "second": torch.rand(6, 3, 32, 32, generator=g) * 2 - 1,
        "gap": torch.tensor([1.0, 3.0, 5.0, 8.0, 10.0, 20.0]),
    }


def test_shapes_and_a_few_steps_reduce_the_loss():
    torch.manual_seed(0)
    model = GapEstimator(TINY)
    batch = _batch()
    assert model(batch["first"], batch["second"]).shape == (6,)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    start = float(gap_loss(model, batch).detach())
    for _ in range(30):
        opt.zero_grad()
        gap_loss(model, batch).backward()
        opt.step()
    assert float(gap_loss(model, batch).detach()) < 0.3 * start


def test_save_load_round_trip_gives_identical_outputs(tmp_path):
    torch.manual_seed(1)
    model = GapEstimator(TINY).eval()
    save_file(model.state_dict(), tmp_path / "model.safetensors")
    torch.manual_seed(2)
    again = GapEstimator(TINY).eval()
    again.load_state_dict(load_file(tmp_path / "model.safetensors"))
    b = _batch()
    assert torch.equal(model(b["first"], b["second"]), again(b["first"], b["second"]))


def test_full_size_encoder_is_resnet50_shaped_and_loads_from_a_local_folder(tmp_path):
    from transformers import ResNetConfig, ResNetModel

    # the full profile's code path with tiny random weights: a bottleneck ResNet saved to and loaded from disk
    ResNetModel(
        ResNetConfig(embedding_size=8, hidden_sizes=[16, 32], depths=[1, 1], layer_type="bottleneck")
    ).save_pretrained(tmp_path / "resnet")
    model = GapEstimator(GapModelConfig(weights=str(tmp_path / "resnet"), head_width=16))
    assert model.encoder.config.layer_type == "bottleneck"
    b = _batch()
    assert model(b["first"], b["second"]).shape == (6,)
    with pytest.raises(InputError, match="train_gap.model.weights=.*missing-folder.*not found"):
        GapEstimator(GapModelConfig(weights=str(tmp_path / "missing-folder")))
    assert ResNetConfig().layer_type == "bottleneck" and list(ResNetConfig().depths) == [3, 4, 6, 3]  # ResNet-50


@given(
    pred=st.lists(st.one_of(st.floats(-5, 1e6), st.just(float("nan")), st.just(float("inf"))), min_size=1, max_size=80)
)
@settings(max_examples=300, deadline=None)
def test_normalised_gaps_always_give_exactly_81_frames(pred):
    gaps = normalise_gaps(np.array(pred), 80)
    assert gaps.dtype == np.int64 and gaps.min() >= 1 and gaps.sum() == 80
    keys = np.concatenate([[0], np.cumsum(gaps)])
    assert keys[-1] == 80 and len(keys) == len(pred) + 1


def test_normalised_gaps_literal_values():
    assert normalise_gaps(np.array([10.0, 10.0, 10.0, 10.0]), 80).tolist() == [20, 20, 20, 20]
    # weights 1, 3 (pred - 1) share 78 frames: 19.5, 58.5 -> 19, 58, one left to the earlier tie -> 20+1, 58+1
    assert normalise_gaps(np.array([2.0, 4.0]), 80).tolist() == [21, 59]
    assert normalise_gaps(np.array([0.0, -3.0, np.nan]), 80).tolist() == [27, 27, 26]
    assert normalise_gaps(np.ones(80), 80).tolist() == [1] * 80
    with pytest.raises(ValueError, match="81 frames into 82"):
        normalise_gaps(np.ones(82), 81)


def test_the_encoder_sees_the_short_side_resized_and_imagenet_statistics():
    cfg = GapModelConfig(
        embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8, input_size=32, normalise="imagenet"
    )
    model = GapEstimator(cfg)
    x = torch.zeros(2, 3, 48, 80)  # mid-grey in [-1, 1]
    seen = model.encoder_input(x)
    assert seen.shape == (2, 3, 32, 53)  # short side 48 -> 32, aspect kept
    expected = (torch.tensor([0.5, 0.5, 0.5]) - torch.tensor([0.485, 0.456, 0.406])) / torch.tensor(
        [0.229, 0.224, 0.225]
    )
    assert torch.allclose(seen[0, :, 5, 5], expected, atol=1e-6)
    assert model(x, x).shape == (2,)
    plain = GapEstimator(GapModelConfig(embedding_size=4, hidden_sizes=[4, 8], depths=[1, 1], head_width=8))
    assert plain.encoder_input(x) is x  # tiny: the frames as prepared


def test_consecutive_gaps_embed_each_key_frame_once_and_equal_the_pairwise_ones():
    torch.manual_seed(0)
    model = GapEstimator(TINY).eval()
    keyframes = torch.rand(2, 5, 3, 32, 32, generator=torch.Generator().manual_seed(1)) * 2 - 1
    calls = []
    model.encoder.register_forward_hook(
        lambda module, args, kwargs, out: calls.append(len(kwargs["pixel_values"])), with_kwargs=True
    )
    with torch.no_grad():
        once = model.consecutive(keyframes)
        pairs = model(keyframes[:, :-1].reshape(-1, 3, 32, 32), keyframes[:, 1:].reshape(-1, 3, 32, 32))
    assert once.shape == (2, 4) and calls == [10, 16]  # 2 x 5 frames, against 2 x (2 x 4) for the pairs
    torch.testing.assert_close(once, pairs.reshape(2, 4), rtol=1e-5, atol=1e-5)
