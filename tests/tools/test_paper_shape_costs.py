"""The full profile fits its GPUs at paper shape, counted on fake tensors (kw.tools.paper_shape_costs): every rollout
component, beside the weights of every model the rollout keeps on the GPU, within the paper's 40 GB A800 in bf16,
LoRA training within 80 GB, ZeRO-2 on 8 GPUs within 40 GB.
The largest shapes are counted: frame-to-frame's 81 frames for the denoising step, 17 key frames for training."""

from __future__ import annotations

import pytest

from kw.tools.paper_shape_costs import (
    GB,
    film_cost,
    gap_estimate,
    generator_training,
    model_weights,
    resident_weights,
    text_encode,
    transformer_step,
    vae_decode,
    vae_encode,
)
from kw.tools.params import compose_params, validate


@pytest.fixture(scope="module")
def full():
    return validate(compose_params(["profile=full"]), "profile=full")


def test_the_full_profile_rolls_out_within_40_gb_in_bf16(full):
    budget = full.rollout.memory_gb * GB
    assert full.rollout.dtype == "bfloat16" and full.rollout.vae_tiling and budget <= 40 * GB
    weights = model_weights()
    assert 5.5e9 < weights["transformer"] / 2 < 5.6e9  # CogVideoX1.5-5B's 5.57 B parameters, 2 bytes each
    assert 4.7e9 < weights["T5"] / 2 < 4.8e9  # T5-XXL's encoder, 4.76 B
    assert full.rollout.text_encoder_on_cpu  # so T5 is not resident on the GPU
    resident = resident_weights(weights, text_on_cpu=True)
    assert resident == sum(weights.values()) - weights["T5"]
    # every model stays on the GPU for the whole rollout: each component runs beside all of their weights
    step = transformer_step(81)
    assert step.weights == weights["transformer"]
    assert resident + step.activations <= budget, (resident, step)
    film = film_cost()
    others = resident - weights["FILM"]
    for k in (33, 17, 9):  # the key-frame budgets FILM fills (frame-to-frame runs no FILM)
        chunk = film.chunk_for(k, budget - others)
        assert others + film.peak(k, chunk) <= budget and chunk >= 4, (k, chunk)
        with_t5 = film.chunk_for(k, budget - others - weights["T5"])  # T5 on the GPU too: it fits, in smaller chunks
        assert others + weights["T5"] + film.peak(k, with_t5) <= budget and with_t5 <= chunk, (k, with_t5)
    assert film.chunk_for(33, budget - others - weights["T5"]) < film.chunk_for(33, budget - others)
    assert others + film.peak(17, 64) > budget  # the old fixed chunk of 64 did not fit
    for component in (vae_encode(), vae_decode(9), gap_estimate(17)):  # the tiled decode grows little with K (every
        # K is in benchmarks/results/paper_scale.md; K = 81 takes two minutes to count)
        assert resident + component.activations <= budget, component
    assert text_encode().weights == weights["T5"]
    assert vae_decode(9, tiled=False).peak > 1.5 * vae_decode(9).peak  # tiling is what bounds the decode


def test_lora_fits_80_gb_and_zero2_on_8_gpus_fits_40_gb():
    lora = generator_training(17, lora_rank=64)
    assert lora.trainable < 0.02 * lora.parameters and lora.peak <= 80 * GB, lora
    zero2 = generator_training(17, gpus=8)
    assert zero2.trainable == zero2.parameters and zero2.peak <= 40 * GB, zero2
    assert generator_training(17, gpus=1).peak > 80 * GB  # full fine-tuning needs the sharding
