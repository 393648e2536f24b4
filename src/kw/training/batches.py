"""The training loop's input pipeline: a ``torch.utils.data.DataLoader`` whose batch sampler is the loop's step
schedule, so that worker processes, pinned memory and prefetching change how fast batches arrive, never which.

Conventions:
- Steps are optimizer updates, 1-based. Update ``s`` takes the global batch :func:`batch_indices` ``(s)`` (dataset
  indices from per-epoch permutations seeded by ``(seed, epoch)``), gives process ``r`` of ``P`` its contiguous
  ``batch / P`` slice, and splits that into ``grad_accum`` micro-batches of ``micro`` samples, in order.
- Each sample is built with torch's RNG seeded by :func:`sample_seed` ``(seed, step, rank, k, position)``, inside
  ``torch.random.fork_rng`` (:class:`SeededSamples`): a sample's random choices (FILM's in-between frame, the VAE's
  clip) depend on where it sits in the schedule alone, not on the worker that builds it or on the RNG state of
  the main process, which the loop seeds separately for the loss's own noise.
- Resume needs no skipping: the sampler starts at the step after the checkpoint (:class:`StepBatchSampler`).
"""

from __future__ import annotations

from typing import Dict, Iterator, List, Sequence, Tuple

import numpy as np
import torch


def batch_indices(step: int, size: int, batch: int, seed: int) -> np.ndarray:
    """Global batch of update ``step`` (1-based): ``batch`` dataset indices ``(batch,) int64`` taken in order from
    an endless sequence of epoch permutations, each ``default_rng([seed, epoch])``. Pure: resume recomputes it."""
    start = (step - 1) * batch
    out = np.empty(batch, np.int64)
    filled = 0
    while filled < batch:
        epoch, offset = divmod(start + filled, size)
        perm = np.random.default_rng([seed, epoch]).permutation(size)
        take = min(batch - filled, size - offset)
        out[filled : filled + take] = perm[offset : offset + take]
        filled += take
    return out


def sample_seed(seed: int, step: int, rank: int, micro_batch: int, position: int) -> int:
    """The torch seed a sample is built with: a function of its place in the schedule only."""
    return int(np.random.default_rng([seed, step, rank, micro_batch, position, 1]).integers(2**62))


def step_seed(seed: int, step: int, rank: int, micro_batch: int) -> int:
    """The torch seed of the loss computation of one micro-batch (noise levels, dropout)."""
    return int(np.random.default_rng([seed, step, rank, micro_batch]).integers(2**62))


def micro_batch_size(batch: int, grad_accum: int, num_processes: int) -> int:
    """Samples per micro-batch of one process: ``batch`` split over ``grad_accum`` micro-batches on each of
    ``num_processes`` processes; an error when it does not divide evenly."""
    micro = batch // (grad_accum * num_processes)
    if micro * grad_accum * num_processes != batch:
        raise ValueError(
            f"loop.batch_size={batch} must be divisible by grad_accum x processes ({grad_accum} x {num_processes})"
        )
    return micro


class StepBatchSampler(torch.utils.data.Sampler):
    """Yields, for steps ``first..last`` and micro-batches ``k = 0..grad_accum-1``, this process's micro-batch as a
    list of ``(dataset index, sample seed)``."""

    def __init__(
        self, size: int, batch: int, grad_accum: int, seed: int, num_processes: int, rank: int, first: int, last: int
    ):
        if size < 1:
            raise ValueError("the training set is empty")
        self.size, self.batch, self.grad_accum, self.seed = size, batch, grad_accum, seed
        self.num_processes, self.rank, self.first, self.last = num_processes, rank, first, last
        self.micro = micro_batch_size(batch, grad_accum, num_processes)

    def __len__(self) -> int:
        return max(0, self.last - self.first + 1) * self.grad_accum

    def __iter__(self) -> Iterator[List[Tuple[int, int]]]:
        for step in range(self.first, self.last + 1):
            mine = batch_indices(step, self.size, self.batch, self.seed).reshape(self.num_processes, -1)[self.rank]
            for k in range(self.grad_accum):
                part = mine[k * self.micro : (k + 1) * self.micro]
                yield [(int(i), sample_seed(self.seed, step, self.rank, k, p)) for p, i in enumerate(part)]


class SeededSamples(torch.utils.data.Dataset):
    """``dataset[(index, seed)]``: ``dataset[index]`` built under torch seed ``seed``, the caller's RNG untouched."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: Tuple[int, int]):
        index, seed = key
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            return self.dataset[index]


def collate(items: Sequence[Dict[str, torch.Tensor]]) -> Dict[str, torch.Tensor]:
    """Samples (dicts of arrays of one shape per key) -> a batch (dict of stacked tensors)."""
    return {k: torch.stack([torch.as_tensor(it[k]) for it in items]) for k in items[0]}


def make_loader(
    dataset, sampler: StepBatchSampler, workers: int = 0, prefetch: int = 2, pin_memory: bool = False
) -> torch.utils.data.DataLoader:
    """The loop's DataLoader: ``workers`` processes (0: built in the main process), each ``prefetch`` micro-batches
    ahead, pinned host memory for a fast copy to the GPU. Order and content do not depend on any of the three."""
    # spawn, not fork: a worker must not inherit the main process's open HDF5 handles or CUDA state; the datasets
    # drop their handles when pickled and reopen them on first access
    extra = dict(prefetch_factor=prefetch, multiprocessing_context="spawn") if workers > 0 else {}
    return torch.utils.data.DataLoader(
        SeededSamples(dataset),
        batch_sampler=sampler,
        num_workers=workers,
        collate_fn=collate,
        pin_memory=pin_memory,
        **extra,
    )
