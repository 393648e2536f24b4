"""Counting what a computation costs without running it: FLOPs and peak live memory on fake tensors.

Models are built and called under torch's ``FakeTensorMode`` (:func:`fake_tensors`): every tensor has a shape, dtype
and device but no storage, so CogVideoX1.5-5B at 768x1360 "runs" on a CPU in about a minute per forward and
allocates nothing. What is counted:

- **FLOPs**: ``torch.utils.flop_counter.FlopCounterMode`` (matrix products, convolutions and attention, which
  dominate; elementwise ops are not counted). CPU attention (``_scaled_dot_product_flash_attention_for_cpu``) is
  registered here with the same formula as the GPU kernels, so a count made on the CPU is the GPU's count.
- **Peak memory**: the given modules' parameters and buffers, plus the most bytes of tensors the call creates that
  are alive at once (every op's outputs, tracked until freed), as an allocator without fragmentation or workspace
  would hold them (torch's ``MemTracker`` refuses modules called more than once, as FILM's are). It is a lower bound on what a GPU needs (the CUDA context, cuDNN workspaces and fragmentation come on
  top); attention is counted as the fused kernels run it (no ``L x L`` matrix), as on a GPU with flash attention.

Conventions: bytes and FLOPs as Python ints; a multiply-add counts 2 FLOPs (torch's convention).
"""

from __future__ import annotations

import contextlib
import gc
import weakref
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_leaves
from torch.utils.weak import WeakIdKeyDictionary

_aten = torch.ops.aten
_registered = False


def _register_cpu_attention() -> None:
    """Give the CPU's fused attention kernel the FLOP formula the CUDA kernels have (torch leaves it uncounted)."""
    global _registered
    if _registered:
        return
    from torch.utils.flop_counter import register_flop_formula, sdpa_flop_count

    @register_flop_formula(_aten._scaled_dot_product_flash_attention_for_cpu)
    def _cpu_sdpa_flop(query_shape, key_shape, value_shape, *args, out_shape=None, **kwargs) -> int:
        return sdpa_flop_count(query_shape, key_shape, value_shape)

    _registered = True


@contextlib.contextmanager
def fake_tensors(dtype: torch.dtype = torch.float32) -> Iterator[None]:
    """Build and run models on fake tensors inside the ``with``; modules built there get ``dtype`` parameters
    (``Module.to(dtype)`` cannot swap fake parameters, so the default dtype is set while they are made)."""
    from torch._subclasses.fake_tensor import FakeTensorMode

    previous = torch.get_default_dtype()
    torch.set_default_dtype(dtype)
    try:
        with FakeTensorMode():
            yield
    finally:
        torch.set_default_dtype(previous)


@dataclass(frozen=True)
class Counted:
    """The cost of one call: FLOPs, and bytes at its peak (``weights`` of the tracked modules + ``activations``)."""

    flops: int
    weights: int
    activations: int

    @property
    def peak(self) -> int:
        return self.weights + self.activations

    def scaled(self, calls: int) -> "Counted":
        """The cost of ``calls`` such calls one after the other: FLOPs add up, the peak does not."""
        return Counted(self.flops * calls, self.weights, self.activations)


class _LiveBytes(TorchDispatchMode):
    """Bytes of the tensor storages that ops create, while they are alive, and their peak. A storage's Python object
    lives exactly as long as the storage (torch preserves it), so a finaliser on it marks the free."""

    def __init__(self):
        super().__init__()
        self.seen = WeakIdKeyDictionary()
        self.current = self.peak = 0

    def _free(self, nbytes: int) -> None:
        self.current -= nbytes

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        inputs = {id(t.untyped_storage()) for t in tree_leaves((args, kwargs)) if isinstance(t, torch.Tensor)}
        for leaf in tree_leaves(out):
            if isinstance(leaf, torch.Tensor):
                storage = leaf.untyped_storage()
                if id(storage) not in inputs and storage not in self.seen:  # a view or in-place op makes none
                    self.seen[storage] = True
                    self.current += storage.nbytes()
                    weakref.finalize(storage, self._free, storage.nbytes())
        self.peak = max(self.peak, self.current)
        return out


def weight_bytes(modules: Sequence[torch.nn.Module]) -> int:
    """Bytes of the parameters and buffers of ``modules`` (each storage once)."""
    storages = {}
    for module in modules:
        for t in [*module.parameters(), *module.buffers()]:
            storages[id(t.untyped_storage())] = t.untyped_storage().nbytes()
    return sum(storages.values())


def count(fn: Callable[[], object], modules: Sequence[torch.nn.Module] = (), grad: bool = False) -> Counted:
    """Run ``fn()`` (on fake tensors, :func:`fake_tensors`) and count its FLOPs and the peak bytes of the tensors
    it creates; ``modules`` are the models whose parameters and buffers count as weights. Without ``grad`` it runs
    under ``torch.no_grad()``, as inference does."""
    from torch.utils.flop_counter import FlopCounterMode

    _register_cpu_attention()
    flops, live = FlopCounterMode(display=False), _LiveBytes()
    with flops, live, (contextlib.nullcontext() if grad else torch.no_grad()):
        fn()
        gc.collect()
    return Counted(flops=int(flops.get_total_flops()), weights=weight_bytes(modules), activations=int(live.peak))
