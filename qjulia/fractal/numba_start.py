"""How numba's CPU target starts in a process that the qjulia command owns: without the
optional dependencies numba imports then and no qjulia kernel uses.

When numba creates its CPU target (the first compile or cache load of a process), it imports
``scipy.linalg`` to find a BLAS for ``np.dot`` / ``np.linalg`` inside jitted code (and numpy's
f2py and array-API modules with it) and ``cffi`` (with its C parser, pycparser) for cffi
functions; together most of a second of a loaded 2-core host, and about a third of what the
command spends before its first ray. No qjulia kernel calls BLAS or cffi, so the command (an
application that owns its process, as for :mod:`qjulia.fractal.simd`) asks, with
:func:`skip_optional_dependencies`, that numba start as if they were not installed: numba
supports that (its linear algebra then says "scipy 0.16+ is required" when a jitted function
calls it, and cffi objects are not typed). Only the target's start sees them missing: they
are importable again right after (the mesher's scipy works as before). Likewise numba's scan
of the installed packages' metadata for ``numba_extensions`` entry points (extension types
for jitted code, which no qjulia kernel uses; 70-90 ms of a loaded host with 180 packages
installed) is skipped: the command's kernels are compiled and typed as without extensions. The library never does
this by itself; ``import qjulia`` changes nothing about numba. This module does not import numba.
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager

__all__ = ["skip_optional_dependencies", "target_start", "OPTIONAL"]

#: what numba's CPU target imports only for features qjulia's kernels do not use
OPTIONAL = ("scipy.linalg", "cffi")

_SKIP = False


def skip_optional_dependencies() -> None:
    """Have numba's CPU target start without OPTIONAL in this process (the qjulia command);
    and, where numba is not imported yet, its internal error messages without colour
    (``NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING``, unless set: numba builds a message, with a
    colorama call, for each overload it tries and drops while it types a kernel, thousands
    per first mesh; none of them is shown). The Dask workers a command starts inherit it."""
    global _SKIP
    _SKIP = True
    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")


@contextmanager
def target_start():
    """Around the call that starts numba's CPU target (:func:`qjulia.fractal.packets.ensure_compiled`):
    where :func:`skip_optional_dependencies` was called, the OPTIONAL modules not yet imported
    read as absent inside the block (``sys.modules[name] = None``: an import raises ImportError,
    which numba takes as not installed), and importable after it; and numba's entry-point scan
    for extensions is marked done."""
    hidden = [m for m in OPTIONAL if _SKIP and m not in sys.modules]
    for m in hidden:
        sys.modules[m] = None
    ep = sys.modules.get("numba.core.entrypoints")
    if _SKIP and ep is not None:   # the first compile or cache load would scan for numba extensions
        ep._already_initialized = True
    try:
        yield
    finally:
        for m in hidden:
            if sys.modules.get(m, 0) is None:
                del sys.modules[m]
