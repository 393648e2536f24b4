"""keyworld: key-frame world models for robot manipulation.

The library behind the DVC pipeline in ``dvc.yaml``; one subpackage per pipeline step, in DAG order:
``kw.data`` (simulate / LIBERO sources, prepare, the prepared format, cameras), ``kw.keyframes`` (RDP, the stage
logic, its figures), ``kw.generator`` (VAE, text encoder, transformer, latent cache, training), ``kw.gaps`` (gap
estimator), ``kw.interp`` (FILM), ``kw.training`` (the one loop, run bookkeeping, sample datasets),
``kw.rollout`` (key frames -> gaps -> in-between frames), ``kw.evaluation`` (quality, judge), ``kw.report``
(paper tables, shared figures) and ``kw.tools`` (CLI, params composition, metric check). The core beside them:
``kw.errors``, ``kw.config`` (strict config loading), ``kw.io`` (atomic artifacts), ``kw.faults``, ``kw.weights``.
See ``docs/architecture.md``.

Importing ``kw`` caps PyTorch's CPU kernels at AVX2 (:func:`cap_cpu_kernels`): ATen and oneDNN pick AVX-512 paths
where the processor has them, and those round differently, so a few thousand training steps on an AVX-512 machine
end at other weights and other metrics than on an AVX2 one. Capped, an AVX-512 machine trains the AVX2 machine's
VAE, FILM and generator (the gap estimator's small ResNet still differs in the last bits: docs/reliability.md).
The cap must be set before torch runs its first kernel, hence here, the one module every ``kw`` import runs; it is
the only code in a package ``__init__.py``, and every stage depends on this file. CUDA is not affected.
"""

import os
import platform

__version__ = "0.1.0"

# Read by each library before its first CPU kernel: ATen's vectorised ops, oneDNN's convolutions, MKL's BLAS
# (conditional numerical reproducibility).
CPU_KERNEL_CAPS = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_CBWR": "AVX2"}
CPU_ISA_CHOICES = ("avx2", "native")  # KW_CPU_ISA: the cap (default), or each library's own choice (faster, other bits)


def cpu_kernel_caps(env, machine: str) -> dict:
    """The variables to add to ``env`` (a mapping like ``os.environ``) on a ``machine`` (``platform.machine()``):
    :data:`CPU_KERNEL_CAPS` less any the user set, on x86-64 when ``KW_CPU_ISA`` is unset or ``avx2``; none for
    ``native`` or another architecture."""
    choice = env.get("KW_CPU_ISA", "avx2")
    if choice not in CPU_ISA_CHOICES:
        from kw.errors import InputError

        raise InputError(
            f"KW_CPU_ISA={choice!r}: must be one of {', '.join(CPU_ISA_CHOICES)} "
            "(avx2: the same kernels on every x86-64 CPU; native: each library's fastest)"
        )
    if choice == "native" or machine.lower() not in ("x86_64", "amd64"):
        return {}
    return {name: value for name, value in CPU_KERNEL_CAPS.items() if name not in env}


def cap_cpu_kernels(env=None, machine: str | None = None) -> dict:
    """Set :func:`cpu_kernel_caps` in ``env`` (default ``os.environ``, which the libraries read); returns what was
    set. Too late once torch has run a CPU kernel in this process."""
    env = os.environ if env is None else env
    caps = cpu_kernel_caps(env, platform.machine() if machine is None else machine)
    env.update(caps)
    return caps


def _cap_or_exit() -> None:
    """At import: a bad ``KW_CPU_ISA`` ends the process with one line on stderr (exit status 2, as a stage's bad
    input does), not a traceback from whichever import came first."""
    from kw.errors import InputError, one_line

    try:
        cap_cpu_kernels()
    except InputError as err:
        import sys

        print(f"kw: error: {one_line(err)}", file=sys.stderr)
        raise SystemExit(2) from None


_cap_or_exit()
