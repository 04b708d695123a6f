"""Vector width of the numba kernels: 512-bit on AVX-512 hosts, by the application's choice.

numba compiles for the host CPU, but LLVM's tuning for AVX-512 Intel CPUs prefers
256-bit vectors (``prefer-256-bit``), so the packet kernels of
:mod:`qjulia.fractal.packets` get ymm code even where zmm registers exist.
Measured on this project's AVX-512 Xeon (1024^2 benchmark render, one run,
packet kernel with and without the flag): 512-bit vectors trace 15-20 % faster
with the same image (see ``tools/bench_render.py --vector-width``).

The only switch numba has is process-wide: the ``NUMBA_CPU_FEATURES``
environment variable, read once when numba creates its CPU target (the first
compile or cache load) and part of numba's cache key (code compiled under other
features is compiled again, once, and cached beside it). So the library never
sets it (``import qjulia`` changes nothing about numba for its users); the
``qjulia`` command, an application that owns its process, calls
:func:`prefer_512_bit` before numba is imported, and so do the benchmark tools.
A library user who wants the same can call it first thing, or set the variable.

Hosts without AVX-512F (AVX2 only) are left alone, and so is a
``NUMBA_CPU_FEATURES`` the user set. This module does not import numba.
"""
from __future__ import annotations

import os
import sys

__all__ = ["wide_features", "prefer_512_bit", "ENV"]

ENV = "NUMBA_CPU_FEATURES"


def wide_features() -> str | None:
    """The host's LLVM feature string with ``-prefer-256-bit`` appended, or None when the
    host has no AVX-512F (then numba's default is already the widest useful width)."""
    import llvmlite.binding as ll
    ll.initialize_native_target()
    feats = ll.get_host_cpu_features().flatten()
    if "+avx512f" not in feats.split(","):
        return None
    return feats + ",-prefer-256-bit"


def prefer_512_bit(environ=None) -> bool:
    """Ask numba for 512-bit vectors on an AVX-512 host, for this process and its children.

    Sets ``NUMBA_CPU_FEATURES`` in environ (default os.environ) only when it is unset,
    the host has AVX-512F and numba is not yet imported (afterwards the setting would
    not take effect in this process). Returns whether it set it.
    """
    env = os.environ if environ is None else environ
    if ENV in env or "numba" in sys.modules:
        return False
    feats = wide_features()
    if feats is None:
        return False
    env[ENV] = feats
    return True
