"""The engine that runs a job's tasks: in this process, or on Dask.

A job (a bricked mesh, a frame set, a tiled render) is a list of tasks, each a pure function
of its arguments (deterministic and retry-safe: running one twice gives the same result, so a
task lost with a worker is simply run again). :meth:`Engine.run` submits them and yields
``(index, result)`` as they finish; the job's driver consumes the results one by one, so it
holds only what it keeps of each.

* :class:`InProcess` (the default): the tasks run one after the other in this process
  (numba's threads still use every core inside each task).
* :class:`DaskEngine`: a ``distributed.Client`` on a ``distributed.LocalCluster`` of N
  single-threaded worker processes (:func:`open_engine` with ``workers=N``; numba is held to
  one thread in each, so N workers use N cores), or on an existing cluster by its scheduler
  address. Dask reschedules the tasks of a worker that dies; a task that raises raises here.
"""
from __future__ import annotations

import logging
import math
import os
import secrets
from contextlib import contextmanager
from functools import partial
from typing import Any, Callable, Iterator, Sequence

__all__ = ["Engine", "InProcess", "DaskEngine", "open_engine", "EngineError", "WORKER_ENV", "CLUSTER_CONFIG",
           "counting_compiles", "guided_groups", "each"]

log = logging.getLogger(__name__)

#: environment of LocalCluster worker processes: one thread each for numba and BLAS, so N
#: single-threaded workers use N cores (no oversubscription)
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}
#: Dask settings of the LocalCluster :func:`open_engine` starts (its scheduler and nannies run
#: in this process, on its event-loop thread): distributed's own diagnostics, left at their
#: defaults, cost this process and each worker a share of a core that the tasks lose on a
#: machine with one core per worker (measured idle, 2 workers: 56, 42 and 41 ms of CPU per
#: second; with these 14, 5 and 6): the statistical profiler of every server's threads (every
#: 10 ms), the event loop's tick (20 ms), the system monitor (500 ms) and the nannies' memory
#: monitor (100 ms; at 500 ms a worker over its memory limit is still stopped)
CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "200ms",
                  "distributed.admin.system-monitor.interval": "2s",
                  "distributed.worker.memory.monitor-interval": "500ms"}


def counting_compiles(fn: Callable, *args) -> tuple[Any, int, float]:
    """fn(*args) in this process (a worker's), and what numba compiled while it ran: (result,
    kernels, CPU seconds of their compilation). A worker compiles a kernel only where the
    on-disk cache (NUMBA_CACHE_DIR, inherited from the command) does not hold it yet; the job
    adds these up, as its own process's compilations are counted by the reporter. Counted on
    the calling thread (a worker of several threads runs other tasks meanwhile)."""
    from ..io.progress import compile_tally
    tally = compile_tally()
    k0, c0 = tally.of_thread()
    res = fn(*args)
    k1, c1 = tally.of_thread()
    return res, k1 - k0, c1 - c0


#: a cluster's task costs the driver (its client and the scheduler, in this process for a
#: LocalCluster) about 3.5-4 ms of CPU whatever the task does, taken from the workers' cores
#: on a machine of one core per worker: :func:`guided_groups` bundles the short tasks of a job,
#: each bundle at most 1 / (GROUP_SHARE * workers) of the estimated work still to run (the
#: bundles shrink towards the end, so the last leave a worker idle for little)
GROUP_SHARE = 2


def guided_groups(costs, workers: int, share: int = GROUP_SHARE, cap: float = math.inf) -> list[int]:
    """Cut tasks, in the order they run (the largest first), into consecutive bundles (guided
    self-scheduling): each bundle takes tasks while its estimated cost stays within the cost
    still to run (itself included) over share * workers and within cap, and at least one
    task. costs: (N,) estimated cost of each task, >= 0 (any unit, cap in the same: a bundle
    past it gains nothing from bundling and holds more results at once). Returns the bundle
    sizes (summing to N); one task per bundle for one worker (bundling gains nothing there
    but a coarser tail)."""
    c = [max(0.0, float(x)) for x in costs]
    if workers <= 1:
        return [1] * len(c)
    rem = sum(c)
    sizes, i = [], 0
    while i < len(c):
        quota = min(rem / (share * workers), cap)
        j, got = i, 0.0
        while j < len(c) and (j == i or got + c[j] <= quota):
            got += c[j]
            j += 1
        sizes.append(j - i)
        rem -= got
        i = j
    return sizes


def each(fn: Callable, items: Sequence[tuple]) -> list:
    """[fn(*args) for args in items]: a bundle of tasks run as one (:func:`guided_groups`)."""
    return [fn(*args) for args in items]


def _star(fn: Callable, args: tuple):
    """fn(*args): one task of :meth:`DaskEngine.run`."""
    return fn(*args)


class EngineError(RuntimeError):
    """The engine cannot be started or reached (one-line message)."""


class Engine:
    """Runs tasks; see the module docs. ``describe`` says what runs them, ``workers`` how many
    processes, ``dashboard`` the Dask dashboard's address (None where there is none)."""
    workers: int = 1
    dashboard: str | None = None
    distributed: bool = False

    @property
    def describe(self) -> str:
        return "in-process"

    def run(self, fn: Callable, tasks: Sequence[tuple], *, names: Sequence[str] | None = None) -> Iterator[tuple[int, Any]]:
        """Run fn(*args) for each args tuple of tasks; yield (index into tasks, result) as each
        finishes (in any order). names: one label per task (Dask keys, dashboard). tasks may
        be a sized iterable whose tuples are made as they are taken
        (:class:`qjulia.distributed.bricks.Tasks`): the first are submitted as they come, so
        they run while the driver makes the rest (DaskEngine sends the rest in graphs that
        double in size: up to half the tasks are made before they are sent)."""
        raise NotImplementedError

    def close(self) -> None:
        pass


class InProcess(Engine):
    """Every task in this process, in order."""

    def run(self, fn, tasks, *, names=None):
        for i, args in enumerate(tasks):
            yield i, fn(*args)


class DaskEngine(Engine):
    """Tasks on a Dask cluster through client (a ``distributed.Client``); cluster: the
    LocalCluster it owns (closed with the engine), or None for a cluster it joined.
    warm_kinds: the kinds of task (a job's names for them: "seed", "brick", ...) that have
    run on this cluster, so their numba kernels are in the on-disk cache (a bricked job runs
    the first task of any other kind alone, :func:`qjulia.distributed.meshjob.run_counted`);
    cache_warm: True once such a lone task compiled nothing (the workers' numba cache was warm:
    later kinds run at once)."""
    distributed = True

    def __init__(self, client, cluster=None, address: str | None = None):
        self.client, self.cluster, self.address = client, cluster, address
        self.warm_kinds: set[str] = set()
        self.cache_warm = False
        self.workers = max(1, len(client.scheduler_info().get("workers", {})))
        self.dashboard = _dashboard(client)

    @property
    def describe(self) -> str:
        if self.cluster is not None:
            return f"a local Dask cluster of {self.workers} single-threaded worker process{'es' if self.workers > 1 else ''}"
        return f"the Dask cluster at {self.address} ({self.workers} workers)"

    def run(self, fn, tasks, *, names=None):
        """Engine.run on the cluster. The tasks go to the scheduler in few messages (a graph of
        one task for each worker, so each starts while the driver makes the rest, then graphs
        of as many as were sent before), and the results are fetched in the event loop's
        background as they finish (as_completed with_results), not one blocking call each:
        measured on this 2-core machine (loaded), 200 trivial tasks: 11.4-13.1 ms of this
        process's CPU a task submitted one by one and fetched by Future.result, 5.3-6.3 ms so."""
        import dask
        from distributed import as_completed
        if not tasks:
            return
        tag = secrets.token_hex(4)   # keys unique per run: a rerun is never served a stale result
        label = names or [f"task{i}" for i in range(len(tasks))]
        futs, chunk, at = [], [], 0
        star = partial(_star, fn)
        def send():
            nonlocal at, chunk
            keys = [f"{label[at + j]}-{tag}" for j in range(len(chunk))]
            # (a graph of many tasks' arrays passes distributed's large-graph warning, which
            # advises loading data with Dask: these arrays are the tasks' own inputs)
            with dask.config.set({"distributed.admin.large-graph-warning-threshold": "64GiB"}):
                futs.extend(self.client.map(star, chunk, key=keys, pure=False))
            at += len(chunk)
            chunk = []
        for args in tasks:
            if at + len(chunk) >= len(tasks):   # more than announced: their results would have no index
                self.client.cancel(futs)
                raise RuntimeError(f"DaskEngine.run: the tasks made more than the {len(tasks)} they announced")
            chunk.append(args)
            # one task a graph until every worker has one, then as many as are out already
            if len(chunk) >= (1 if len(futs) < self.workers else len(futs)) or at + len(chunk) == len(tasks):
                send()
        if chunk or at != len(tasks):   # an iterable shorter than its len(): never a silent short job
            self.client.cancel(futs)
            raise RuntimeError(f"DaskEngine.run: the tasks made {at + len(chunk)} of the {len(tasks)} they announced")
        index = {f.key: i for i, f in enumerate(futs)}
        try:
            # this client's loop: as_completed defaults to the newest client's, whose thread
            # would fetch this client's results on this client's connections (a tornado
            # stream written from two threads: an AssertionError, the result never comes)
            for batch in as_completed(futs, loop=self.client.loop, with_results=True).batches():
                for fut, res in batch:
                    i = index[fut.key]
                    futs[i] = None          # release it on the cluster
                    fut.release()
                    yield i, res
        finally:
            live = [f for f in futs if f is not None]
            if live:
                self.client.cancel(live)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _dashboard(client) -> str | None:
    try:
        import bokeh  # noqa: F401  (distributed serves its dashboard only with bokeh)
    except ImportError:
        return None
    try:
        return client.dashboard_link
    except Exception:   # no dashboard on that scheduler
        return None


#: seconds to wait for a TCP connection to a scheduler address before giving up: a refused
#: port fails at once, a host that does not answer fails after this (the Dask handshake
#: that follows keeps its own, longer timeout)
PROBE_TIMEOUT_S = 5.0


def _probe_scheduler(address: str, timeout: float) -> None:
    """EngineError at once when nothing listens at a tcp:// (or bare host:port) scheduler
    address, instead of Dask's 30 s of retries; other protocols (tls://, inproc://, ...) are
    left to Dask."""
    import socket
    from distributed.comm import parse_address, parse_host_port
    try:
        proto, loc = parse_address(address)
        if proto != "tcp":
            return
        host, port = parse_host_port(loc)
    except (ValueError, TypeError):
        return   # Dask's own message names what is wrong with the address
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as e:
        why = "no answer" if isinstance(e, TimeoutError) else (e.strerror or type(e).__name__)
        raise EngineError(f"cannot reach the Dask scheduler at {address} ({why.lower()})") from None


@contextmanager
def open_engine(workers: int | None = None, scheduler: str | None = None, *,
                memory_limit: str | float = "auto", timeout: float = 30.0) -> Iterator[Engine]:
    """The engine for a job: a LocalCluster of `workers` single-threaded worker processes
    (workers >= 1), the cluster at the scheduler address, or (neither) :class:`InProcess`.
    Closed (the LocalCluster shut down) when the block ends. EngineError (one line) when
    the cluster cannot be started or reached."""
    if workers is not None and scheduler is not None:
        raise EngineError("give either a number of workers or a scheduler address, not both")
    if workers is None and scheduler is None:
        yield InProcess()
        return
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise EngineError("the Dask engine needs the packages dask and distributed (pip install dask distributed)") from None
    if scheduler is not None:
        _probe_scheduler(scheduler, min(timeout, PROBE_TIMEOUT_S))
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as e:
            raise EngineError(f"cannot reach the Dask scheduler at {scheduler} ({type(e).__name__}: "
                              f"{str(e).splitlines()[0] if str(e) else 'no answer'})") from None
        engine = DaskEngine(client, address=scheduler)
    else:
        if int(workers) < 1:
            raise EngineError(f"workers must be >= 1, got {workers}")
        env = dict(WORKER_ENV)
        if "NUMBA_CPU_FEATURES" in os.environ:   # the vector width the qjulia command chose
            env["NUMBA_CPU_FEATURES"] = os.environ["NUMBA_CPU_FEATURES"]
        import dask
        try:
            # the servers and the nannies read the settings when they start, and each nanny
            # hands its copy of the configuration to its worker process
            with dask.config.set(CLUSTER_CONFIG):
                cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                       dashboard_address=":0",   # any free port (never a clash on 8787)
                                       memory_limit=memory_limit, env=env,
                                       # (CRITICAL: a worker whose heartbeat meets the closing scheduler
                                       # logs a CommClosedError traceback at ERROR on a job that
                                       # succeeded; a task's failure reaches the driver as its exception)
                                       silence_logs=logging.CRITICAL)
                # results fetched from the workers themselves, not relayed by the scheduler
                # (which runs in this process too: measured 0.41 against 0.50 CPU-s of this
                # process per 68 tasks of 0.5 MB)
                client = Client(cluster, direct_to_workers=True)
        except OSError as e:
            raise EngineError(f"cannot start a local Dask cluster ({e.strerror or e})") from None
        engine = DaskEngine(client, cluster=cluster)
    from .numba_env import NumbaEnvPlugin
    try:
        # numba in each worker of our own cluster reads the worker's env (WORKER_ENV:
        # NUMBA_NUM_THREADS=1), also where the driver's main module imported numba into the
        # worker before the nanny set that env; a scheduler the user runs keeps its own
        # workers' setup (a plugin would stay registered there after the job)
        if scheduler is None:
            engine.client.register_plugin(NumbaEnvPlugin())
        yield engine
    finally:
        engine.close()

