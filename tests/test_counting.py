"""kw.counting: FLOPs and peak bytes of calls on fake tensors, against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kw.counting import KINDS, Counted, Machine, count, fake_tensors, measure_machine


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
        model = torch.nn.Sequential(
            torch.nn.Conv2d(3, 16, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(16, 16, 3, padding=1)
        )
        x = torch.randn(2, 3, 32, 32)
        counted = count(lambda: model(x), [model])
    assert next(model.parameters()).dtype == torch.bfloat16
    one = 2 * 16 * 32 * 32 * 2  # one (2, 16, 32, 32) bf16 feature map
    assert counted.activations == 2 * one  # the first conv's output and the ReLU's, then the second conv's
    assert counted.flops == 2 * 2 * 32 * 32 * 16 * (3 * 9 + 16 * 9)
    assert counted.scaled(50).flops == 50 * counted.flops and counted.scaled(50).peak == counted.peak


def test_each_op_is_recorded_with_its_kind_flops_and_the_bytes_it_reads_and_writes():
    with fake_tensors():
        layer = torch.nn.Linear(64, 32)
        x = torch.randn(8, 64)
        counted = count(lambda: layer(x), [layer])
    # aten.t (a view: no bytes), then addmm reading bias, x and the weight and writing the output
    assert counted.op_flops.tolist() == [0, 2 * 8 * 64 * 32]
    assert counted.op_bytes.tolist() == [0, (32 + 8 * 64 + 64 * 32 + 8 * 32) * 4]
    assert [KINDS[k] for k in counted.op_kinds] == ["other", "matmul"]
    assert counted.ops == 2 and counted.bytes_moved == 11392
    assert counted.scaled(3).ops == 6 and counted.scaled(3).bytes_moved == 3 * 11392
    with fake_tensors():
        conv, image = torch.nn.Conv2d(3, 8, 3), torch.randn(1, 3, 16, 16)
        q = torch.randn(1, 2, 16, 8)
        kinds = count(lambda: (conv(image), torch.nn.functional.scaled_dot_product_attention(q, q, q))).op_kinds
    assert [KINDS[k] for k in kinds] == ["convolution", "attention"]
    # a convolution's rate goes by its FLOPs per output pixel, 2 c_in c_out k^2: the same at any image size
    with fake_tensors():
        conv = torch.nn.Conv2d(3, 8, 3)
        images = [torch.randn(n, 3, s, s) for n, s in ((1, 16), (4, 40))]
        sizes = [count(lambda: conv(x)) for x in images]
    assert [c.op_sizes[c.op_kinds == 2].tolist() for c in sizes] == [[2 * 3 * 8 * 9], [2 * 3 * 8 * 9]]


def test_the_roofline_takes_the_longer_of_compute_and_memory_plus_a_cost_per_op():
    counted = Counted(
        0,
        0,
        0,
        op_flops=np.array([1e9, 0.0, 1e6, 1e6]),
        op_bytes=np.array([1e6, 1e9, 0.0, 0.0]),
        op_kinds=np.array([1, 0, 1, 2]),
        op_sizes=np.array([1e9, 0.0, 1e6, 72.0]),
    )
    machine = Machine(
        curves={
            "matmul": ((1e6, 1e9), (1e10, 1e11)),
            "convolution": ((72.0,), (1e9,)),
            "memory": ((1e6, 1e9), (1e11, 1e10)),
        },
        seconds_per_op=1e-5,
    )
    # 1e9 FLOPs at the large-product rate (0.01 s > 1e6 B at the small operands' 1e11 B/s), 1e9 bytes at the large
    # operands' rate (0.1 s), 1e6 FLOPs at the small-product rate, 1e6 FLOPs of convolution at its own rate; and
    # 1e-5 s for each of the four
    assert machine.seconds(counted) == pytest.approx(0.01 + 0.1 + 1e-4 + 1e-3 + 4e-5)
    assert machine.seconds(counted.scaled(2)) == pytest.approx(2 * machine.seconds(counted))
    # halfway in log FLOPs between the two measured sizes the rate is halfway between their rates; attention has no
    # curve here, so it runs at the matrix products'
    halfway = Counted(
        0,
        0,
        0,
        op_flops=np.array([np.sqrt(1e15)]),
        op_bytes=np.zeros(1),
        op_kinds=np.array([3]),
        op_sizes=np.array([np.sqrt(1e15)]),
    )
    assert machine.seconds(halfway) == pytest.approx(np.sqrt(1e15) / 5.5e10 + 1e-5)


def test_the_machine_is_measured_at_each_size_in_order():  # what it measures is timing: not asserted
    machine = measure_machine(
        matmul_sizes=(256, 16), conv_channels=(8,), attention_lengths=(32,), stream_elements=(1 << 10,), repeats=2
    )
    assert machine.curves["matmul"][0] == (2.0 * 16**3, 2.0 * 256**3)
    assert machine.curves["convolution"][0] == (2.0 * 8 * 8 * 9,)
    assert all(np.isfinite(rates).all() for _, rates in machine.curves.values())
    assert machine.curves["memory"][0] == (3.0 * 4 * 1024,)
    assert machine.seconds_per_op > 0 and machine.bytes_per_s > 0
