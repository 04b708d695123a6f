"""numba's configuration in a Dask worker made to match the worker's environment.

A Dask nanny sets its ``env`` (for a qjulia LocalCluster :data:`~qjulia.distributed.engine.WORKER_ENV`:
``NUMBA_NUM_THREADS=1``, and ``NUMBA_CPU_FEATURES``) in the worker process only after
multiprocessing's spawn has re-imported the driver's main module there. Where that module
imports numba at its top (a script that imports qjulia's job modules, tools/bench_distributed.py),
numba read its configuration before the variables existed: the worker's numba then starts a
pool of one thread per core (not 1) when its first parallel kernel loads from the cache, and
the next compilation, whose ``reload_config`` sees the new ``NUMBA_*`` variables, raises
"Cannot set NUMBA_NUM_THREADS to a different value once the threads have been launched".
:class:`NumbaEnvPlugin` re-reads numba's configuration when each worker starts, before any
task (and so before numba's threads); a worker whose main module did not import numba is left
alone (numba reads the environment when it is imported).
"""
from __future__ import annotations

import logging
import sys

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["NumbaEnvPlugin", "sync_numba_config"]

log = logging.getLogger(__name__)


def sync_numba_config() -> bool:
    """Have numba's configuration, in this process, read the environment as it is now (numba's
    ``config.reload_config``, and the size of the thread pool its parallel module took from
    it), where numba is imported and its thread pool not started yet.
    True where it re-read it; False where numba is not imported (nothing to do) or its threads
    already run (their number cannot change any more: logged as a warning where the
    environment asks for another number)."""
    config = sys.modules.get("numba.core.config")
    if config is None:
        return False
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    if parallel is not None and parallel._is_initialized:
        import os
        want = os.environ.get("NUMBA_NUM_THREADS")
        if want is not None and want != str(config.NUMBA_NUM_THREADS):
            log.warning("numba's %d threads already run in this worker; NUMBA_NUM_THREADS=%s is not applied",
                        config.NUMBA_NUM_THREADS, want)
        return False
    config.reload_config()
    if parallel is not None:   # its pool size is taken from the configuration when it is imported
        parallel.NUM_THREADS = parallel.get_thread_count()
    return True


class NumbaEnvPlugin(WorkerPlugin):
    """Dask worker plugin: :func:`sync_numba_config` when a worker starts (registered by
    :func:`qjulia.distributed.engine.open_engine`; a Dask setup of one's own can register it
    with ``client.register_plugin(NumbaEnvPlugin())``)."""
    name = "qjulia-numba-env"
    idempotent = True

    def setup(self, worker) -> None:
        sync_numba_config()
