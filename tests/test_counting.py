"""kw.counting: FLOPs and peak bytes of calls on fake tensors, against values worked out by hand."""

from __future__ import annotations

import torch

from kw.counting import count, fake_tensors


def test_a_linear_layer_counts_its_multiply_adds_and_its_bytes():
    with fake_tensors():
        layer = torch.nn.Linear(64, 32)
        x = torch.randn(8, 64)
        counted = count(lambda: layer(x), [layer])
    assert counted.flops == 2 * 8 * 64 * 32
    assert counted.weights == (64 * 32 + 32) * 4
    assert counted.activations == 8 * 32 * 4  # the output (x was made before counting began)


def test_cpu_attention_counts_as_the_gpu_kernels_do():
    with fake_tensors():
        q, k, v = (torch.randn(1, 2, 16, 8) for _ in range(3))
        counted = count(lambda: torch.nn.functional.scaled_dot_product_attention(q, k, v))
    assert counted.flops == 2 * (2 * 1 * 2 * 16 * 16 * 8)  # q k^T and (softmax) v, each 2 L^2 d per head
    assert counted.activations < 16 * 16 * 2 * 4  # no L x L matrix is held, as in a fused kernel


def test_the_peak_is_what_is_alive_at_once_in_the_model_dtype():
    with fake_tensors(torch.bfloat16):
        model = torch.nn.Sequential(torch.nn.Conv2d(3, 16, 3, padding=1), torch.nn.ReLU(),
                                    torch.nn.Conv2d(16, 16, 3, padding=1))
        x = torch.randn(2, 3, 32, 32)
        counted = count(lambda: model(x), [model])
    assert next(model.parameters()).dtype == torch.bfloat16
    one = 2 * 16 * 32 * 32 * 2  # one (2, 16, 32, 32) bf16 feature map
    assert counted.activations == 2 * one  # the first conv's output and the ReLU's, then the second conv's
    assert counted.flops == 2 * 2 * 32 * 32 * 16 * (3 * 9 + 16 * 9)
    assert counted.scaled(50).flops == 50 * counted.flops and counted.scaled(50).peak == counted.peak
