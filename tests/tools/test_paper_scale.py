"""The full profile fits its GPUs at paper shape, counted on fake tensors (kw.tools.paper_scale): every rollout
component within the paper's 40 GB A800 in bf16, LoRA training within 80 GB, ZeRO-2 on 8 GPUs within 40 GB.
The largest shapes are counted: frame-to-frame's 81 frames for the denoising step, 17 key frames for training."""

from __future__ import annotations

import pytest

from kw.tools.paper_scale import (GB, film_cost, gap_estimate, generator_training, text_encode, transformer_step,
                                  vae_decode, vae_encode)
from kw.tools.params import compose_params, validate


@pytest.fixture(scope="module")
def full():
    return validate(compose_params(["profile=full"]), "profile=full")


def test_the_full_profile_rolls_out_within_40_gb_in_bf16(full):
    budget = full.rollout.memory_gb * GB
    assert full.rollout.dtype == "bfloat16" and full.rollout.vae_tiling and budget <= 40 * GB
    step = transformer_step(81)
    assert 5.5e9 < step.weights / 2 < 5.6e9  # CogVideoX1.5-5B's 5.57 B parameters, 2 bytes each
    assert step.peak <= budget, step
    film = film_cost()
    for k in (81, 33, 17, 9):
        chunk = film.chunk_for(k, budget)
        assert film.peak(k, chunk) <= budget and chunk >= 4, (k, chunk)
    assert film.peak(17, 64) > budget  # the old fixed chunk of 64 did not fit
    for component in (text_encode(), vae_encode(), vae_decode(9), gap_estimate(17)):
        assert component.peak <= budget, component
    assert vae_decode(9, tiled=False).peak > 1.5 * vae_decode(9).peak  # tiling is what bounds the decode


def test_lora_fits_80_gb_and_zero2_on_8_gpus_fits_40_gb():
    lora = generator_training(17, lora_rank=64)
    assert lora.trainable < 0.02 * lora.parameters and lora.peak <= 80 * GB, lora
    zero2 = generator_training(17, gpus=8)
    assert zero2.trainable == zero2.parameters and zero2.peak <= 40 * GB, zero2
    assert generator_training(17, gpus=1).peak > 80 * GB  # full fine-tuning needs the sharding
