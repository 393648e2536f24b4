"""The loop's input pipeline (kw.training.batches): the step schedule as a batch sampler, one seed per sample, and
a DataLoader whose workers change nothing but speed."""

import numpy as np
import pytest
import torch

from kw.training.batches import SeededSamples, StepBatchSampler, batch_indices, micro_batch_size, sample_seed
from kw.training.config import LoopConfig
from kw.training.loop import fit


class NoisyToy(torch.utils.data.Dataset):
    """Like a FILM triplet: a random choice inside __getitem__ (the loop must seed it)."""

    def __init__(self):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(24, 4, generator=g)

    def __len__(self):
        return 24

    def __getitem__(self, i):
        jitter = torch.randn(4) * 0.1
        return {"x": self.x[i] + jitter, "y": (self.x[i] + jitter).sum(0, keepdim=True)}


def test_the_sampler_is_the_step_schedule():
    sampler = StepBatchSampler(size=10, batch=8, grad_accum=2, seed=3, num_processes=2, rank=1, first=2, last=4)
    batches = list(sampler)
    assert len(batches) == len(sampler) == 3 * 2
    for n, batch in enumerate(batches):
        step, k = 2 + n // 2, n % 2
        mine = batch_indices(step, 10, 8, 3).reshape(2, -1)[1]  # rank 1's half of the global batch
        assert [i for i, _ in batch] == list(mine[2 * k : 2 * k + 2])
        assert [s for _, s in batch] == [sample_seed(3, step, 1, k, p) for p in range(2)]
    with pytest.raises(ValueError, match="divisible by grad_accum x processes"):
        StepBatchSampler(size=10, batch=6, grad_accum=2, seed=0, num_processes=2, rank=0, first=1, last=1)


def test_the_micro_batch_is_the_batch_split_over_accumulation_and_processes(tmp_path):
    assert micro_batch_size(32, 1, 1) == 32
    assert micro_batch_size(32, 2, 4) == 4
    assert micro_batch_size(8, 8, 1) == 1
    for batch, accum, processes in ((6, 4, 1), (8, 3, 1), (4, 1, 8)):
        with pytest.raises(
            ValueError,
            match=rf"loop.batch_size={batch} must be divisible by grad_accum x processes "
            rf"\({accum} x {processes}\)",
        ):
            micro_batch_size(batch, accum, processes)
    model = torch.nn.Linear(4, 1)
    loop = LoopConfig(steps=2, batch_size=6, grad_accum=4, checkpoint_every=1, log_every=1)
    with pytest.raises(ValueError, match="loop.batch_size=6 must be divisible"):  # before any checkpoint is touched
        fit(model, lambda m, b: m(b["x"]).sum(), NoisyToy(), loop, tmp_path / "ckpt", "fp")
    assert not (tmp_path / "ckpt").exists()


def test_a_sample_depends_on_its_seed_only():
    samples = SeededSamples(NoisyToy())
    torch.manual_seed(1)
    a = samples[(5, 42)]
    state = torch.get_rng_state()
    b = samples[(5, 42)]
    assert torch.equal(a["x"], b["x"]) and torch.equal(torch.get_rng_state(), state)  # caller's RNG untouched
    assert not torch.equal(samples[(5, 43)]["x"], a["x"])


def _fit(tmp_path, name, **loop):
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Dropout(0.1), torch.nn.Linear(8, 1))
    cfg = LoopConfig(steps=6, batch_size=4, grad_accum=2, lr=1e-2, checkpoint_every=3, log_every=1, **loop)
    loss = lambda m, b: torch.nn.functional.mse_loss(m(b["x"]), b["y"])  # noqa: E731
    result = fit(model, loss, NoisyToy(), cfg, tmp_path / name, "fp")
    return result, model


def test_workers_change_nothing_but_speed(tmp_path):
    serial, a = _fit(tmp_path, "serial")
    parallel, b = _fit(tmp_path, "workers", workers=2, prefetch=3)
    assert serial.losses == parallel.losses
    for x, y in zip(a.state_dict().values(), b.state_dict().values()):
        assert torch.equal(x, y)
    assert np.isfinite([r["loss"] for r in serial.losses]).all()
