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
None: not known in advance), ``ph.advance(n)`` adds n. Kernel compilation is a phase of its
own: inside :func:`watch_compiles`, numba's compile events (sent only when a kernel is really
compiled, never when it is loaded from numba's on-disk cache) open a "compile" phase, nested in
the running phase if there is one, counting kernels; it ends when the running phase moves on.

:class:`Reporter` itself shows nothing (subclasses override ``on_start``, ``on_update``,
``on_end``); :class:`LogReporter` logs one line per finished phase on the ``qjulia.progress``
logger at INFO; the command line draws tqdm bars. Every reporter keeps the phases' wall
times in ``times`` (seconds by name, summed when a name repeats).
"""
from __future__ import annotations

import logging
import time
from contextlib import contextmanager

__all__ = ["Phase", "Reporter", "LogReporter", "reporter", "watch_compiles"]

log = logging.getLogger("qjulia.progress")


class Phase:
    """One phase of a job: name, unit, done and total units (total None: unknown), depth
    (0 for a stage's phases, 1 for a compile phase nested in one), start time t0 and, once
    ended, elapsed seconds. Call it as ``phase(done, total=None)``."""

    def __init__(self, rep: "Reporter", name: str, total: int | None, unit: str | None, depth: int):
        self._rep = rep
        self.name, self.unit, self.depth = name, unit, depth
        self.total = None if total is None else int(total)
        self.done = 0
        self.t0 = time.perf_counter()
        self.elapsed: float | None = None

    def __call__(self, done: int, total: int | None = None) -> None:
        self.done = int(done)
        if total is not None:
            self.total = int(total)
        self._rep._updated(self)

    def advance(self, n: int = 1) -> None:
        self(self.done + n)


class Reporter:
    """Keeps the running phase (and a nested compile phase) and their times; shows nothing."""

    def __init__(self):
        self.current: Phase | None = None
        self.nested: Phase | None = None
        self.times: dict[str, float] = {}

    # what stages call
    def phase(self, name: str, total: int | None = None, unit: str | None = "step") -> Phase:
        """End the running phase and start the next one; returns its callback. unit None:
        the phase is timed, not counted."""
        self.end()
        self.current = Phase(self, name, total, unit, 0)
        self.on_start(self.current)
        return self.current

    def end(self) -> None:
        """End the running phase (if any): it is complete."""
        self._end_nested()
        if self.current is not None:
            ph, self.current = self.current, None
            self._finish(ph)

    def abandon(self) -> None:
        """Drop the running phases without ending them (the job failed or was interrupted):
        ``on_abandon`` is called for each, ``on_end`` is not."""
        for ph in (self.nested, self.current):
            if ph is not None:
                self.on_abandon(ph)
        self.nested = self.current = None

    # what watch_compiles calls
    def compile_started(self, kernel: str) -> None:
        if self.nested is None:
            depth = 0 if self.current is None else 1
            ph = Phase(self, "compile", None, "kernel", depth)
            if depth == 0:
                self.current = ph
            else:
                self.nested = ph
            self.on_start(ph)

    def compile_finished(self) -> None:
        ph = self.nested or self.current
        if ph is not None and ph.name == "compile":
            ph.advance(1)

    # for subclasses
    def on_start(self, ph: Phase) -> None:
        pass

    def on_update(self, ph: Phase) -> None:
        pass

    def on_end(self, ph: Phase) -> None:
        pass

    def on_abandon(self, ph: Phase) -> None:
        pass

    # internals
    def _updated(self, ph: Phase) -> None:
        if ph is self.current and self.nested is not None:   # the compile in it is over
            self._end_nested()
        self.on_update(ph)

    def _end_nested(self) -> None:
        if self.nested is not None:
            ph, self.nested = self.nested, None
            self._finish(ph)

    def _finish(self, ph: Phase) -> None:
        if ph.total is None or ph.done > ph.total:
            ph.total = ph.done
        ph.done = ph.total
        ph.elapsed = time.perf_counter() - ph.t0
        self.times[ph.name] = self.times.get(ph.name, 0.0) + ph.elapsed
        self.on_end(ph)


_PLURAL = {"vertex": "vertices"}


def units(n: int, unit: str | None) -> str:
    """'1 block', '3 blocks', '' for unit None (a phase timed, not counted)."""
    if unit is None:
        return ""
    return f"{n} {unit if n == 1 else _PLURAL.get(unit, unit + 's')}"


class LogReporter(Reporter):
    """One INFO line per finished phase on the ``qjulia.progress`` logger, e.g.
    ``mesh: sample: 4411 blocks in 3.21 s``; label: the job's name."""

    def __init__(self, label: str = ""):
        super().__init__()
        self.label = f"{label}: " if label else ""

    def on_start(self, ph: Phase) -> None:
        if ph.name == "compile":   # tens of seconds on a first run: say so before, not only after
            log.info("%scompile: compiling the numba kernels (first run; they are cached for later runs) ...",
                     self.label)

    def on_end(self, ph: Phase) -> None:
        note = " (first run: numba caches them for later runs)" if ph.name == "compile" else ""
        u = units(ph.done, ph.unit)
        log.info("%s%s: %s%.2f s%s", self.label, ph.name, f"{u} in " if u else "", ph.elapsed, note)


def reporter(progress: Reporter | None) -> Reporter:
    """The reporter a stage reports to: progress itself, or a silent one for None."""
    if progress is None:
        return Reporter()
    if not isinstance(progress, Reporter):
        raise TypeError(f"progress must be a qjulia.io.progress.Reporter or None, got {type(progress).__name__}")
    return progress


@contextmanager
def watch_compiles(rep: Reporter):
    """Report numba compilations (cache misses) inside the block to rep as "compile" phases."""
    from numba.core import event

    class Listener(event.Listener):
        depth = 0   # a kernel compiles the kernels it calls inside its own event: count the outer one

        def on_start(self, ev):
            self.depth += 1
            if self.depth == 1:
                fn = getattr((ev.data or {}).get("dispatcher"), "py_func", None)
                rep.compile_started(getattr(fn, "__name__", "kernel"))

        def on_end(self, ev):
            self.depth -= 1
            if self.depth == 0:
                rep.compile_finished()

    with event.install_listener("numba:compile", Listener()):
        yield rep
