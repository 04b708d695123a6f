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
installed) is skipped: the command's kernels are compiled and typed as without extensions.

``import numba`` itself (:func:`skip_optional_dependencies` hooks the command's first import of
it, :class:`_NumbaImport`) runs without three things it does not need there: ``yaml`` (numba
reads a ``.numba_config.yaml`` with it, so it is hidden only where the working directory has
none), ``scipy`` (imported only for a version check) and the body of ``importlib.metadata``
(imported for the extension scan above, which the command marks done: numba gets a stand-in
that imports the real module on its first attribute read, :class:`_Metadata`). They are
importable again right after. A kernel loaded from numba's cache starts numba's runtime only,
not the whole target context numba refreshes before each load (:func:`_light_cache_loads`: the
lowering modules, which only a compile needs, and numba's compiler refreshes it then
itself). The library never does any of this by itself; ``import qjulia`` changes nothing about numba. This module does not import
numba.
"""
from __future__ import annotations

import importlib.abc
import importlib.util
import os
import sys
import types
from contextlib import contextmanager

__all__ = ["skip_optional_dependencies", "target_start", "OPTIONAL", "IMPORT_OPTIONAL"]

#: what numba's CPU target imports only for features qjulia's kernels do not use
OPTIONAL = ("scipy.linalg", "cffi")
#: what ``import numba`` imports and the command does not use (yaml only without a numba config file)
IMPORT_OPTIONAL = ("yaml", "scipy")
#: numba's config file, read with yaml from the working directory
NUMBA_CONFIG = ".numba_config.yaml"

_SKIP = False


def skip_optional_dependencies() -> None:
    """Have numba's CPU target start without OPTIONAL in this process (the qjulia command);
    and, where numba is not imported yet, the first ``import numba`` without IMPORT_OPTIONAL
    and with ``importlib.metadata`` loaded lazily (:class:`_NumbaImport`), and numba's internal
    error messages without colour (``NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING``, unless set:
    numba builds a message, with a colorama call, for each overload it tries and drops while it
    types a kernel, thousands per first mesh; none of them is shown). The Dask workers a
    command starts inherit the variable."""
    global _SKIP
    _SKIP = True
    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", "1")
        if not any(isinstance(f, _NumbaImport) for f in sys.meta_path):
            sys.meta_path.insert(0, _NumbaImport())


@contextmanager
def _hidden(names):
    """Inside the block the modules `names` not yet imported read as absent (an import raises
    ImportError); afterwards they are importable again."""
    hidden = [m for m in names if m not in sys.modules]
    for m in hidden:
        sys.modules[m] = None
    try:
        yield
    finally:
        for m in hidden:
            if sys.modules.get(m, 0) is None:
                del sys.modules[m]


class _Metadata(types.ModuleType):
    """Stands for importlib.metadata while numba is imported: an attribute read imports the
    real module and reads it there (numba.core.entrypoints keeps this object and reads it only
    in its extension scan)."""

    def __getattr__(self, attr):
        if sys.modules.get(self.__name__) is self:   # read while numba is imported: the real one now
            del sys.modules[self.__name__]
        import importlib.metadata as real
        return getattr(real, attr)


@contextmanager
def _metadata_on_demand():
    """Inside the block ``import importlib.metadata`` (not yet imported) gives a :class:`_Metadata`;
    afterwards it imports the real module again."""
    name = "importlib.metadata"
    if name in sys.modules:
        yield
        return
    stand_in = _Metadata(name)
    stand_in.__spec__ = None
    sys.modules[name] = stand_in
    try:
        yield
    finally:
        if sys.modules.get(name) is stand_in:
            del sys.modules[name]


class _NumbaImport(importlib.abc.MetaPathFinder):
    """A one-shot finder for the top-level ``numba`` package: the real spec, whose loader runs
    numba's ``__init__`` with IMPORT_OPTIONAL hidden (yaml only where the working directory has
    no NUMBA_CONFIG) and importlib.metadata on demand; then the real loader is put back on the module
    and the finder leaves sys.meta_path."""

    def find_spec(self, name, path=None, target=None):
        if name != "numba":
            return None
        try:
            sys.meta_path.remove(self)
        except ValueError:
            pass
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        spec.loader = _Wrapped(spec.loader)
        return spec


class _Wrapped(importlib.abc.Loader):
    def __init__(self, real):
        self.real = real

    def create_module(self, spec):
        return self.real.create_module(spec)

    def exec_module(self, module):
        names = IMPORT_OPTIONAL if not os.path.isfile(NUMBA_CONFIG) else tuple(m for m in IMPORT_OPTIONAL if m != "yaml")
        try:
            with _hidden(names), _metadata_on_demand():
                self.real.exec_module(module)
        finally:
            module.__loader__ = self.real
            if module.__spec__ is not None:
                module.__spec__.loader = self.real


@contextmanager
def target_start():
    """Around the call that starts numba's CPU target (:func:`qjulia.fractal.packets.ensure_compiled`):
    where :func:`skip_optional_dependencies` was called, the OPTIONAL modules not yet imported
    read as absent inside the block (``sys.modules[name] = None``: an import raises ImportError,
    which numba takes as not installed), and importable after it; and numba's entry-point scan
    for extensions is marked done."""
    ep = sys.modules.get("numba.core.entrypoints")
    if _SKIP and ep is not None:   # the first compile or cache load would scan for numba extensions
        ep._already_initialized = True
    if _SKIP:
        _light_cache_loads()
    with _hidden(OPTIONAL if _SKIP else ()):
        yield


def _light_cache_loads() -> None:
    """A kernel loaded from numba's on-disk cache starts only what running it needs: numba's
    ``Cache.load_overload`` refreshes the whole target context first (imports every lowering
    module numba has, string, set, dict, random, linalg, ..., and installs their registries:
    about a third of a second, a quarter of the command's start-up), which only typing and
    lowering a new kernel need, and numba's compiler refreshes it itself before it compiles
    (``CompilerBase``). A cached kernel's machine code needs numba's runtime (NRT: its
    allocator's symbols), so that is initialised as the refresh would. Installed once, in the
    command's process only (:func:`skip_optional_dependencies`), and only where numba's Cache
    has the two methods the load needs (else numba's own load runs)."""
    from numba.core import caching
    cache = caching.Cache
    if getattr(cache, "_qjulia_light", False) or not all(
            hasattr(cache, m) for m in ("_load_overload", "_guard_against_spurious_io_errors")):
        return

    def load_overload(self, sig, target_context):
        from numba.core.runtime import rtsys
        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload.__doc__ = cache.load_overload.__doc__
    cache.load_overload = load_overload
    cache._qjulia_light = True
