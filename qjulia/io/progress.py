"""Progress of a job, phase by phase: what stage pipelines call and front ends show.

A stage takes ``progress: Reporter | None`` (keyword-only) and reports each real phase of
its work, in order::

    rep = reporter(progress)                   # None: a Reporter that shows nothing
    ph = rep.phase("sample", unit="block")     # ends the phase before, starts this one
    sample_sparse(..., progress=ph)            # inner loops call ph(done, total)
    rep.phase("extract", total=k, unit="block")
    ...
    rep.end()                                  # ends the last phase

A :class:`Phase` counts real units of work (rays, blocks, steps, files, kernels):
``ph(done, total)`` sets them (total may grow while the work is found, as in a flood fill;
None: not known in advance), ``ph.advance(n)`` adds n, ``ph.note(text)`` says what it is doing
now (e.g. which task of a long phase runs). Starting a phase and every update check for a
Ctrl-C that was recorded but lost on the way (:func:`qjulia.io.interrupt.check`).

Kernel compilation is not a phase: numba compiles a kernel the first time it is called with no
copy in numba's on-disk cache, in the middle of whatever phase calls it. :func:`compile_tally`
counts every compilation of the process (numba's compile events, sent only when a kernel is
really compiled, never when it is loaded from the cache); inside :func:`watch_compiles` a
reporter is told of each one, takes its seconds out of the running phase's time (phase times
are work, not compilation), says once that compilation is going on, and once, at
:meth:`Reporter.close`, how many kernels it compiled in how long. :func:`phase_clock`
keeps stage timings (a job's ``phase_s``) the same way.

:class:`Reporter` itself shows nothing (subclasses override the ``on_*`` methods);
:class:`LogReporter` logs one line per finished phase on the ``qjulia.progress`` logger at INFO,
and a heartbeat line while a phase runs long; the command line draws tqdm bars. Every reporter
keeps the phases' times in ``times`` (seconds by name, summed when a name repeats; "compile":
the compilation seconds).
"""
from __future__ import annotations

import logging
import threading
import time
import weakref
from contextlib import contextmanager

from . import interrupt

__all__ = ["Phase", "Reporter", "LogReporter", "Prefixed", "reporter", "watch_compiles", "compile_tally",
           "phase_clock", "units", "HEARTBEAT_S"]

log = logging.getLogger("qjulia.progress")

#: seconds a phase runs without a line before :class:`LogReporter` logs a heartbeat
HEARTBEAT_S = 30.0


class Phase:
    """One phase of a job: name, unit, done and total units (total None: unknown), start time
    t0, compile_s (seconds of numba compilation while it ran, not counted in its time) and,
    once ended, elapsed seconds (wall time less compile_s). Call it as
    ``phase(done, total=None)``. depth: 0 (phases do not nest; kept for reporters that
    indent by it)."""

    depth = 0

    def __init__(self, rep: "Reporter", name: str, total: int | None, unit: str | None):
        self._rep = rep
        self.name, self.unit = name, unit
        self.total = None if total is None else int(total)
        self.done = 0
        self.t0 = time.perf_counter()
        self.compile_s = 0.0
        self.elapsed: float | None = None

    def __call__(self, done: int, total: int | None = None) -> None:
        interrupt.check()
        self.done = int(done)
        if total is not None:
            self.total = int(total)
        self._rep._updated(self)

    def advance(self, n: int = 1) -> None:
        self(self.done + n)

    def note(self, text: str) -> None:
        """Say what the phase is doing now (shown by the front end, not counted)."""
        interrupt.check()
        self._rep.on_note(self, str(text))

    def seconds(self) -> float:
        """Seconds of work so far (or in all, once ended): wall time less compilation."""
        if self.elapsed is not None:
            return self.elapsed
        return max(0.0, time.perf_counter() - self.t0 - self.compile_s)


class Reporter:
    """Keeps the running phase, the phases' times and the compilations it was told of; shows
    nothing. ``heartbeat_s``: seconds without an update or line after which ``on_heartbeat``
    is called for a running phase, from a helper thread (None: never)."""

    heartbeat_s: float | None = None

    def __init__(self):
        self.current: Phase | None = None
        self.times: dict[str, float] = {}
        self.compiled = 0          # kernels numba compiled while this reporter watched
        self.compile_s = 0.0       # ... and their seconds
        self._said_compiling = False
        self._closed = False
        self._beat: threading.Event | None = None
        self.last_shown = time.perf_counter()   # when the front end last showed something

    # what stages call
    def phase(self, name: str, total: int | None = None, unit: str | None = "step") -> Phase:
        """End the running phase and start the next one; returns its callback. unit None:
        the phase is timed, not counted."""
        interrupt.check()
        self.end()
        self.current = Phase(self, name, total, unit)
        self.on_start(self.current)
        self._start_heartbeat()
        return self.current

    def end(self) -> None:
        """End the running phase (if any): it is complete."""
        if self.current is not None:
            ph, self.current = self.current, None
            self._finish(ph)

    def abandon(self) -> None:
        """Drop the running phase without ending it (the job failed or was interrupted):
        ``on_abandon`` is called for it, ``on_end`` is not."""
        if self.current is not None:
            self.on_abandon(self.current)
        self.current = None
        self._stop_heartbeat()

    def close(self) -> None:
        """The job is over: end the running phase, report the compilations (once, with their
        count and seconds, when there were any) and stop the heartbeat."""
        self.end()
        self._stop_heartbeat()
        if not self._closed and self.compiled:
            self.on_compiled(self.compiled, self.compile_s)
        self._closed = True

    # what watch_compiles calls
    def compile_started(self, kernel: str) -> None:
        if not self._said_compiling:
            self._said_compiling = True
            self.on_compiling(kernel)

    def compile_finished(self, seconds: float = 0.0) -> None:
        self.compiled += 1
        self.compile_s += seconds
        self.times["compile"] = self.compile_s
        if self.current is not None:
            self.current.compile_s += seconds
        self.on_compile(self.compiled)

    # for subclasses
    def on_start(self, ph: Phase) -> None:
        pass

    def on_update(self, ph: Phase) -> None:
        pass

    def on_end(self, ph: Phase) -> None:
        pass

    def on_abandon(self, ph: Phase) -> None:
        pass

    def on_note(self, ph: Phase, text: str) -> None:
        pass

    def on_heartbeat(self, ph: Phase) -> None:
        pass

    def on_compiling(self, kernel: str) -> None:
        """The first compilation this reporter is told of has started."""

    def on_compile(self, kernels: int) -> None:
        """A compilation ended (kernels: how many so far)."""

    def on_compiled(self, kernels: int, seconds: float) -> None:
        """At close: the compilations, in all."""

    # internals
    def _updated(self, ph: Phase) -> None:
        self.on_update(ph)

    def _finish(self, ph: Phase) -> None:
        if ph.total is None or ph.done > ph.total:
            ph.total = ph.done
        ph.done = ph.total
        ph.elapsed = max(0.0, time.perf_counter() - ph.t0 - ph.compile_s)
        self.times[ph.name] = self.times.get(ph.name, 0.0) + ph.elapsed
        self.on_end(ph)

    def _start_heartbeat(self) -> None:
        if self.heartbeat_s is None or self._beat is not None:
            return
        self._beat = stop = threading.Event()
        threading.Thread(target=_heartbeat, args=(weakref.ref(self), stop, float(self.heartbeat_s)),
                         name="qjulia-progress-heartbeat", daemon=True).start()

    def _stop_heartbeat(self) -> None:
        if self._beat is not None:
            self._beat.set()
            self._beat = None


def _heartbeat(ref, stop: threading.Event, every: float) -> None:
    """The heartbeat thread of a reporter: on_heartbeat(running phase) when nothing was shown
    for `every` seconds; ends with the reporter (a weak reference) or its stop event."""
    while not stop.wait(max(0.01, min(every, 1.0) / 4)):
        rep = ref()
        if rep is None:
            return
        ph = rep.current
        if ph is not None and time.perf_counter() - rep.last_shown >= every:
            rep.last_shown = time.perf_counter()
            rep.on_heartbeat(ph)
        del rep, ph


class Prefixed(Reporter):
    """A view of reporter parent for a sub-job: its phases are the parent's, named
    ``"PREFIX NAME"`` (e.g. "reference trace" for the reference render of
    ``--measure-error``)."""

    def __init__(self, parent: Reporter, prefix: str):
        super().__init__()
        self.parent, self.prefix = parent, prefix

    def phase(self, name: str, total: int | None = None, unit: str | None = "step") -> Phase:
        return self.parent.phase(f"{self.prefix} {name}", total, unit)

    def end(self) -> None:
        self.parent.end()

    def abandon(self) -> None:
        self.parent.abandon()

    def close(self) -> None:
        self.parent.end()


_PLURAL = {"vertex": "vertices"}


def units(n: int, unit: str | None) -> str:
    """'1 block', '3 blocks', '' for unit None (a phase timed, not counted)."""
    if unit is None:
        return ""
    return f"{n} {unit if n == 1 else _PLURAL.get(unit, unit + 's')}"


class LogReporter(Reporter):
    """One INFO line per finished phase on the ``qjulia.progress`` logger, e.g.
    ``mesh: sample: 4411 blocks in 3.21 s``, a heartbeat line (``mesh: brick: 3/8 bricks so
    far, 30 s``) when a phase runs HEARTBEAT_S without one, a line per note, and for
    compilation one line when it starts and one at :meth:`close`; label: the job's name."""

    heartbeat_s = HEARTBEAT_S

    def __init__(self, label: str = ""):
        super().__init__()
        self.label = f"{label}: " if label else ""

    def _say(self, msg: str, *args) -> None:
        self.last_shown = time.perf_counter()
        log.info(msg, *args)

    def on_start(self, ph: Phase) -> None:
        self.last_shown = time.perf_counter()

    def on_end(self, ph: Phase) -> None:
        u = units(ph.done, ph.unit)
        self._say("%s%s: %s%.2f s", self.label, ph.name, f"{u} in " if u else "", ph.elapsed)

    def on_note(self, ph: Phase, text: str) -> None:
        self._say("%s%s: %s", self.label, ph.name, text)

    def on_heartbeat(self, ph: Phase) -> None:
        if ph.unit is None:
            done = "running"
        elif ph.total:
            done = f"{ph.done}/{units(ph.total, ph.unit)} ({100.0 * ph.done / ph.total:.0f}%)"
        else:
            done = f"{units(ph.done, ph.unit)}"
        self._say("%s%s: %s so far, %.0f s", self.label, ph.name, done, ph.seconds())

    def on_compiling(self, kernel: str) -> None:   # tens of seconds: say so before, not only after
        self._say("%scompile: compiling the numba kernels (first run; they are cached for later runs) ...",
                  self.label)

    def on_compiled(self, kernels: int, seconds: float) -> None:
        self._say("%scompile: %s in %.2f s (first run: numba caches them for later runs)", self.label,
                  units(kernels, "kernel"), seconds)


def reporter(progress: Reporter | None) -> Reporter:
    """The reporter a stage reports to: progress itself, or a silent one for None."""
    if progress is None:
        return Reporter()
    if not isinstance(progress, Reporter):
        raise TypeError(f"progress must be a qjulia.io.progress.Reporter or None, got {type(progress).__name__}")
    return progress


class _Tally:
    """Every numba compilation of the process since the first :func:`compile_tally` call:
    kernels (outermost compilations: a kernel compiles the kernels it calls inside its own),
    seconds (wall), cpu_seconds (CPU time of the compiling thread: what a loaded host does not
    inflate) and the reporters told of each (:func:`watch_compiles`); :meth:`of_thread`: the
    same counts of the calling thread alone (a compilation is counted by the thread that ran
    it, so tasks on the threads of one process do not count each other's)."""

    def __init__(self):
        self.kernels = 0
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self.watchers: list[Reporter] = []
        self._lock = threading.Lock()
        self._local = threading.local()

    def _mine(self):
        loc = self._local
        if not hasattr(loc, "depth"):
            loc.depth, loc.kernels, loc.cpu_seconds, loc.t0, loc.c0 = 0, 0, 0.0, 0.0, 0.0
        return loc

    def of_thread(self) -> tuple[int, float]:
        """(kernels, CPU seconds) this thread compiled since the first compile_tally call."""
        loc = self._mine()
        return loc.kernels, loc.cpu_seconds

    def started(self, kernel: str) -> None:
        loc = self._mine()
        loc.depth += 1
        if loc.depth != 1:
            return
        loc.t0, loc.c0 = time.perf_counter(), time.thread_time()
        for rep in list(self.watchers):
            rep.compile_started(kernel)

    def ended(self) -> None:
        loc = self._mine()
        loc.depth -= 1
        if loc.depth != 0:
            return
        dt, dc = time.perf_counter() - loc.t0, time.thread_time() - loc.c0
        loc.kernels += 1
        loc.cpu_seconds += dc
        with self._lock:
            self.kernels += 1
            self.seconds += dt
            self.cpu_seconds += dc
        for rep in list(self.watchers):
            rep.compile_finished(dt)


_TALLY: _Tally | None = None


def compile_tally() -> _Tally:
    """The process's compilation tally (``kernels``, ``seconds``), counting from its first call
    (which registers a listener for numba's compile events; numba is imported then). Where
    numba cannot be imported (the numpy backend runs without it) nothing compiles: a tally
    that stays at zero."""
    global _TALLY
    if _TALLY is None:
        try:
            from numba.core import event
        except ImportError:
            return _Tally()

        tally = _Tally()

        class Listener(event.Listener):
            def on_start(self, ev):
                fn = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
                tally.started(getattr(fn, "__name__", "kernel"))

            def on_end(self, ev):
                tally.ended()

        event.register("numba:compile", Listener())
        _TALLY = tally
    return _TALLY


@contextmanager
def watch_compiles(rep: Reporter):
    """Tell rep of the numba compilations (cache misses) inside the block (see the module docs)."""
    tally = compile_tally()
    tally.watchers.append(rep)
    try:
        yield rep
    finally:
        tally.watchers.remove(rep)


def phase_clock(start: float):
    """(phase seconds dict, lap) for a stage's timings: lap(name) adds the seconds since the
    previous lap (or since start, a time.perf_counter() value) to phase[name], less the numba
    compilation in them, which goes to phase["compile"]."""
    tally = compile_tally()
    phase: dict[str, float] = {"compile": 0.0}
    clock = [start, tally.seconds]

    def lap(name: str) -> None:
        now, c = time.perf_counter(), tally.seconds
        dc = c - clock[1]
        phase[name] = phase.get(name, 0.0) + max(0.0, now - clock[0] - dc)
        phase["compile"] += dc
        clock[0], clock[1] = now, c

    return phase, lap
