"""Counting what a computation costs without running it: FLOPs and peak live memory on fake tensors.

Models are built and called under torch's ``FakeTensorMode`` (:func:`fake_tensors`): every tensor has a shape, dtype
and device but no storage, so CogVideoX1.5-5B at 768x1360 "runs" on a CPU in about a minute per forward and
allocates nothing. What is counted:

- **FLOPs**: ``torch.utils.flop_counter.FlopCounterMode`` (matrix products, convolutions and attention, which
  dominate; elementwise ops are not counted). CPU attention (``_scaled_dot_product_flash_attention_for_cpu``) is
  registered here with the same formula as the GPU kernels, so a count made on the CPU is the GPU's count.
- **Peak memory**: the given modules' parameters and buffers, plus the most bytes of tensors the call creates that
  are alive at once (every op's outputs, tracked until freed), as an allocator without fragmentation or workspace
  would hold them (torch's ``MemTracker`` refuses modules called more than once, as FILM's are). It is a lower
  bound on what a GPU needs (the CUDA context, cuDNN workspaces and fragmentation come on top); attention is
  counted as the fused kernels run it (no ``L x L`` matrix), as on a GPU with flash attention.

- **Per op**, for a time estimate: each op's kind (matrix product, convolution, attention, other), FLOPs and the
  bytes it reads and writes (its tensor arguments and results; views move none). :class:`Machine` turns them into
  seconds with a roofline: an op takes the longer of its FLOPs at the rate its kind runs at for its size and its
  bytes at the memory rate, plus a fixed cost per op (dispatch, kernel launch). The rates are measured by
  :func:`measure_machine` on microbenchmarks, never fitted to the call being predicted.

Conventions: bytes and FLOPs as Python ints; a multiply-add counts 2 FLOPs (torch's convention).
"""

from __future__ import annotations

import contextlib
import functools
import gc
import time
import weakref
from dataclasses import dataclass, field
from typing import Callable, Dict, Iterator, Sequence, Tuple

import numpy as np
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
    """The cost of one call: FLOPs, and bytes at its peak (``weights`` of the tracked modules + ``activations``);
    ``op_flops`` / ``op_bytes`` ``(N,) float64`` and ``op_kinds`` ``(N,) int`` (an index of :data:`KINDS`) per op,
    in call order, for :meth:`Machine.seconds`, with ``op_sizes`` ``(N,) float64``, what the op's rate depends on
    (:func:`op_size`); ``calls`` such calls one after the other."""

    flops: int
    weights: int
    activations: int
    op_flops: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False, repr=False)
    op_bytes: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False, repr=False)
    op_kinds: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), compare=False, repr=False)
    op_sizes: np.ndarray = field(default_factory=lambda: np.zeros(0), compare=False, repr=False)
    calls: int = 1

    @property
    def peak(self) -> int:
        return self.weights + self.activations

    @property
    def ops(self) -> int:
        return len(self.op_flops) * self.calls

    @property
    def bytes_moved(self) -> int:
        return int(self.op_bytes.sum()) * self.calls

    def scaled(self, calls: int) -> "Counted":
        """The cost of ``calls`` such calls one after the other: FLOPs add up, the peak does not."""
        return Counted(
            self.flops * calls,
            self.weights,
            self.activations,
            self.op_flops,
            self.op_bytes,
            self.op_kinds,
            self.op_sizes,
            self.calls * calls,
        )


# the kinds of op whose FLOPs run at a rate of their own (each measured by measure_machine); "other" ops are priced
# by their bytes alone
KINDS = ("other", "matmul", "convolution", "attention")


def op_kind(name: str) -> int:
    """The :data:`KINDS` index of an aten op (``name``: its overload packet's name, e.g. ``addmm``)."""
    if name in ("mm", "addmm", "bmm", "baddbmm"):
        return 1
    if "convolution" in name:
        return 2
    if "attention" in name:
        return 3
    return 0


def op_size(kind: int, flops: float, out: object) -> float:
    """What an op's FLOP rate depends on: its FLOPs for matrix products and attention; for a convolution its FLOPs
    per output pixel (``2 c_in c_out k^2 / groups``), since a convolution of few channels runs slowly however large
    its images or batch are."""
    if KINDS[kind] == "convolution" and isinstance(out, torch.Tensor) and out.dim() > 2 and out.numel():
        return flops * out.shape[1] / out.numel()
    return flops


@dataclass(frozen=True)
class Machine:
    """A roofline per kind of op, with a fixed cost per op. An op of kind ``k`` with ``f`` FLOPs moving ``b`` bytes
    takes ``max(f / rate_k(s), b / memory(b)) + seconds_per_op``, ``s`` its :func:`op_size`.
    ``curves[k] = (sizes, rates)``: the rates (FLOPs/s) measured at increasing sizes, interpolated in log size and
    held flat outside them, since small products and convolutions run further below the peak than large ones (a
    kind without a curve uses ``matmul``'s). ``curves["memory"] = (bytes, bytes/s)`` likewise: small operands stay
    in cache, and a large fresh output is paged in as it is written, at a fraction of the streaming rate."""

    curves: Dict[str, Tuple[Tuple[float, ...], Tuple[float, ...]]]
    seconds_per_op: float

    @property
    def flops_per_s(self) -> float:
        """The highest matrix-product rate measured."""
        return float(max(self.curves["matmul"][1]))

    @property
    def bytes_per_s(self) -> float:
        """The memory rate at the largest size measured."""
        return float(self.curves["memory"][1][-1])

    def _rate(self, kind: str, size: np.ndarray) -> np.ndarray:
        sizes, rates = self.curves.get(kind, self.curves["matmul"])
        return np.interp(np.log(np.maximum(size, 1.0)), np.log(sizes), rates)

    def seconds(self, counted: Counted) -> float:
        """Predicted seconds of ``counted`` (which must have been counted per op, as :func:`count` does)."""
        f, kinds = counted.op_flops, counted.op_kinds
        rate = np.full(len(f), np.inf)
        for index, kind in enumerate(KINDS[1:], start=1):
            mine = kinds == index
            rate[mine] = self._rate(kind, counted.op_sizes[mine])
        b = counted.op_bytes
        per_op = np.maximum(f / rate, b / self._rate("memory", b))
        return float(per_op.sum() + len(per_op) * self.seconds_per_op) * counted.calls


def _best_seconds(fn: Callable[[], object], repeats: int, sync: Callable[[], None]) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        sync()
        t0 = time.perf_counter()
        fn()
        sync()
        best = min(best, time.perf_counter() - t0)
    return best


def measure_machine(
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
    matmul_sizes: Sequence[int] = (32, 64, 128, 256, 512, 1024),
    conv_channels: Sequence[int] = (8, 16, 32, 64, 128),
    attention_lengths: Sequence[int] = (64, 256, 1024, 2048),
    stream_elements: Sequence[int] = (1 << 16, 1 << 18, 1 << 20, 1 << 23, 1 << 25),
    repeats: int = 5,
) -> Machine:
    """The rates of :class:`Machine` on this device, from microbenchmarks (best of ``repeats``):

    - seconds per op: a forward of 20 blocks of ``Linear(16, 16)``, ``LayerNorm`` and ``GELU`` on 4 tokens (no
      FLOPs to speak of), divided by its counted ops: what an op costs inside a model's forward (module calls,
      dispatch, allocation), several times a bare op's;
    - FLOPs/s (a bare op's cost taken off each call): square matrix products of each of ``matmul_sizes``; 3x3
      convolutions of ``c -> c`` channels on 16 images of 64x64 (a chunk of frames: operands beyond the caches) for
      each of ``conv_channels``; attention of 2 heads of 64 over each of ``attention_lengths`` tokens;
    - bytes/s: an elementwise add of two vectors of each of ``stream_elements`` into a new one (two read, one
      written, as an op that allocates its output)."""
    device = torch.device(device)
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else (lambda: None)
    randn = functools.partial(torch.randn, device=device, dtype=dtype)
    with torch.no_grad():
        one = torch.ones(1, device=device, dtype=dtype)
        bare = _best_seconds(lambda: [torch.add(one, one) for _ in range(1000)], repeats, sync) / 1000
        blocks = [m for _ in range(20) for m in (torch.nn.Linear(16, 16), torch.nn.LayerNorm(16), torch.nn.GELU())]
        tiny, tokens = torch.nn.Sequential(*blocks).to(device, dtype).eval(), randn(1, 4, 16)
        per_op = (
            _best_seconds(lambda: [tiny(tokens) for _ in range(100)], repeats, sync)
            / 100
            / count(lambda: tiny(tokens)).ops
        )

        def curve(cases):  # (size, work, call): the rate of each, work per second
            sizes, rates = [], []
            for size, work, fn in sorted(cases, key=lambda case: case[0]):
                calls = max(1, int(2**24 // work))  # small calls are timed many at a time
                seconds = _best_seconds(lambda: [fn() for _ in range(calls)], repeats, sync) / calls
                sizes.append(float(size))
                rates.append(work / max(seconds - bare, seconds / 2))  # (a noisy bare cost takes off at most half)
            return tuple(sizes), tuple(rates)

        def matmul(n):
            a = randn(n, n)
            return 2 * n**3, 2 * n**3, lambda: torch.mm(a, a)

        def conv(c):
            x, w = randn(16, c, 64, 64), randn(c, c, 3, 3)
            return 2 * c * c * 9, 2 * c * c * 9 * 16 * 64 * 64, lambda: torch.nn.functional.conv2d(x, w, padding=1)

        def attention(length):
            q = randn(1, 2, length, 64)
            flops = 4 * 2 * length**2 * 64
            return flops, flops, lambda: torch.nn.functional.scaled_dot_product_attention(q, q, q)

        def stream(n):
            x = randn(n)
            return 3 * n * x.element_size(), 3 * n * x.element_size(), lambda: torch.add(x, x)

        curves = {
            "matmul": curve(map(matmul, matmul_sizes)),
            "convolution": curve(map(conv, conv_channels)),
            "attention": curve(map(attention, attention_lengths)),
            "memory": curve(map(stream, stream_elements)),
        }
    return Machine(curves=curves, seconds_per_op=per_op)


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


# ops that read metadata only: no data moves and no kernel runs
_METADATA = {
    _aten.size.default,
    _aten.sym_size.default,
    _aten.stride.default,
    _aten.sym_stride.default,
    _aten.storage_offset.default,
    _aten.numel.default,
    _aten.sym_numel.default,
    _aten.dim.default,
    torch.ops.prim.device.default,
    torch.ops.prim.layout.default,
}


def _tensor_bytes(t: torch.Tensor) -> int:
    """Bytes an op touches in ``t``: its elements, at most its storage (an expanded tensor reads each once)."""
    return min(t.numel() * t.element_size(), t.untyped_storage().nbytes())


class _OpCosts(TorchDispatchMode):
    """Each op's FLOPs (torch's FLOP formulas) and the bytes of its tensor arguments and results (0 for views)."""

    def __init__(self):
        super().__init__()
        from torch.utils.flop_counter import flop_registry

        self.registry = flop_registry
        self.flops, self.bytes, self.kinds, self.sizes = [], [], [], []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        if func in _METADATA:
            return out
        formula = self.registry.get(func._overloadpacket)
        self.flops.append(formula(*args, **kwargs, out_val=out) if formula else 0)
        moved = (
            0
            if func.is_view
            else sum(_tensor_bytes(t) for t in tree_leaves((args, kwargs, out)) if isinstance(t, torch.Tensor))
        )
        self.bytes.append(moved)
        self.kinds.append(op_kind(func._overloadpacket.__name__))
        self.sizes.append(op_size(self.kinds[-1], self.flops[-1], out))
        return out


def count(fn: Callable[[], object], modules: Sequence[torch.nn.Module] = (), grad: bool = False) -> Counted:
    """Run ``fn()`` (on fake tensors, :func:`fake_tensors`, or real ones) and count its FLOPs, the peak bytes of the
    tensors it creates and each op's FLOPs and bytes; ``modules`` are the models whose parameters and buffers count
    as weights. Without ``grad`` it runs under ``torch.no_grad()``, as inference does."""
    from torch.utils.flop_counter import FlopCounterMode

    _register_cpu_attention()
    flops, live, ops = FlopCounterMode(display=False), _LiveBytes(), _OpCosts()
    # entered last, the FLOP counter sees each op first and decomposes those it has no formula for, so the per-op
    # record below it sees what runs
    with live, ops, flops, contextlib.nullcontext() if grad else torch.no_grad():
        fn()
        gc.collect()
    return Counted(
        flops=int(flops.get_total_flops()),
        weights=weight_bytes(modules),
        activations=int(live.peak),
        op_flops=np.asarray(ops.flops, np.float64),
        op_bytes=np.asarray(ops.bytes, np.float64),
        op_kinds=np.asarray(ops.kinds, np.int64),
        op_sizes=np.asarray(ops.sizes, np.float64),
    )
