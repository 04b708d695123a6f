"""Ctrl-C for a command that owns its process: a SIGINT is never lost, and never raised where
it cannot travel.

Python's own SIGINT handler raises KeyboardInterrupt in whatever Python code the main thread
runs next. Two kinds of code cannot carry it to the command:

* **callbacks from compiled code.** A numba kernel that returns arrays calls back into the
  interpreter while it boxes them: ``numba.core.serialize._numba_unpickle``, a Python
  function, fetches each array's type. A SIGINT that arrives while the kernel runs is
  handled there, on the kernel's way out, and numba's boxing code does not check the failed
  call: the kernel returns a tuple with a NULL item (a segfault when it is unpacked), or a
  result with the exception still set (SystemError), or, where something on the way clears
  the error, the result: the interrupt is gone, the job runs on and writes its outputs.
* **finalizers** (``__del__``, ``weakref.finalize``): the interpreter prints and drops an
  exception raised in them ("Exception ignored in ...").
* **LLVM's callbacks** (ctypes callbacks of llvmlite: the object cache's notify and getbuffer
  hooks, which numba's cache load goes through). ctypes drops an exception raised in one; a
  getbuffer hook that drops it hands LLVM no object code, LLVM compiles the cached kernel's
  empty module, and numba then writes the kernel's environment through a null global
  (a segfault, about one run in twenty when the re-sent SIGINT of item 2 landed in a load).
  Every frame of ``llvmlite.binding`` counts: its Python code only wraps C calls and these
  callbacks, so the deferral there is microseconds.

:func:`catch_sigint` installs, for the length of a command, a handler that

1. records the SIGINT (:attr:`SigintState.interrupted`), whatever happens next;
2. raises KeyboardInterrupt at once in ordinary code; inside such a callback it returns
   instead and re-sends SIGINT to the main thread RETRY_S later, until one lands in
   ordinary code (the kernel has returned by then);
3. :func:`check` raises KeyboardInterrupt when a SIGINT was recorded: the progress phases call
   it, and :meth:`qjulia.io.files.OutputSet.commit` calls it with its signals held, just
   before its first rename. So a SIGINT at any moment before a commit stops it, whatever
   swallowed the exception on the way.

A library user who never enters :func:`catch_sigint` keeps Python's handler, and
:func:`check` does nothing.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from typing import Iterator

__all__ = ["SigintState", "catch_sigint", "check", "interrupted", "record", "note_written", "is_sigint_handler",
           "RETRY_S"]

#: seconds between re-sent SIGINTs while one waits for ordinary code
RETRY_S = 0.02

_current: "SigintState | None" = None


def _in_callback(frame) -> bool:
    """Whether the main thread, at frame, runs code that cannot carry an exception out: numba's
    boxing callback, a finalizer or llvmlite (the frame itself or one of its callers)."""
    f = frame
    while f is not None:
        code = f.f_code
        mod = f.f_globals.get("__name__", "")
        if code.co_name == "__del__":
            return True
        if code.co_name == "_numba_unpickle" and mod == "numba.core.serialize":
            return True
        if mod == "weakref" and code.co_name in ("__call__", "_exitfunc"):
            return True
        if mod.startswith("llvmlite.binding"):   # LLVM's callbacks into Python (ctypes)
            return True
        f = f.f_back
    return False


class SigintState:
    """What :func:`catch_sigint` saw during one command: ``interrupted`` (a SIGINT arrived),
    ``written`` (the paths that output sets committed, in order)."""

    def __init__(self):
        self.interrupted = False
        self.written: list = []
        self._deferred = False
        self._active = False
        self._pipe: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._main = threading.main_thread().ident
        self._hook = sys.unraisablehook

    def handler(self, signum, frame) -> None:
        """The SIGINT handler (see the module docs). It takes no lock (it may run inside any
        code of the main thread, its own wake-up included): it wakes the re-sender through a
        pipe."""
        self.interrupted = True
        if not self._active:
            return
        if frame is not None and _in_callback(frame):
            self._deferred = True
            self._poke()
            return
        self._deferred = False
        raise KeyboardInterrupt

    def unraisable(self, u) -> None:
        """``sys.unraisablehook`` while inside: after a SIGINT, an exception in a finaliser is
        dropped (an object the interrupt left half-built — llvmlite's ``OutputString`` when the
        signal lands inside numba's compiler — fails in its ``__del__``, and the command is
        stopping anyway); before it, the previous hook reports it as usual."""
        if not self.interrupted:
            self._hook(u)

    def _poke(self) -> None:
        try:
            os.write(self._pipe[1], b"!")
        except (BlockingIOError, OSError, TypeError):   # full (it is awake already), or closed
            pass

    def _start(self) -> None:
        self._pipe = os.pipe()
        os.set_blocking(self._pipe[1], False)
        self._active = True
        self._thread = threading.Thread(target=self._resender, args=(self._pipe[0],), name="qjulia-sigint",
                                        daemon=True)
        self._thread.start()

    def _resender(self, fd: int) -> None:
        """While a SIGINT waits for ordinary code: send it again RETRY_S after each deferral."""
        while True:
            try:
                os.read(fd, 512)
            except OSError:
                return
            if not self._active:
                return
            time.sleep(RETRY_S)
            if self._deferred and self._active:
                signal.pthread_kill(self._main, signal.SIGINT)

    def _stop(self) -> None:
        self._active = False
        self._deferred = False
        if self._thread is not None:
            self._poke()
            self._thread.join()
            os.close(self._pipe[0])
            os.close(self._pipe[1])
            self._thread = self._pipe = None


def _drain() -> None:
    """A Python call: a SIGINT tripped meanwhile is handled at its start (CPython checks for
    pending signals when a function starts)."""


@contextmanager
def catch_sigint(*, process: bool = False) -> Iterator[SigintState]:
    """Handle SIGINT as the module docs say while inside (main thread only); yields the
    command's :class:`SigintState`. process: the caller owns the process and ends it on leaving
    (the qjulia command), so after a SIGINT finaliser errors stay silent until the exit too. Where SIGINT has another handler than Python's default
    (ignored, as in a job started in the background, or an application's own), it is left
    alone and the state never records anything."""
    global _current
    st = SigintState()
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield st
        return
    prev = _current
    st._start()
    _current = st
    st._hook = sys.unraisablehook
    sys.unraisablehook = st.unraisable
    old = signal.signal(signal.SIGINT, st.handler)
    try:
        yield st
    finally:
        st._stop()
        _drain()
        signal.signal(signal.SIGINT, old)
        if sys.unraisablehook == st.unraisable and not (process and st.interrupted):
            sys.unraisablehook = st._hook
        _current = prev


def interrupted() -> bool:
    """Whether a SIGINT arrived inside the running :func:`catch_sigint` (False outside)."""
    return _current is not None and _current.interrupted


def check() -> None:
    """KeyboardInterrupt when a SIGINT arrived inside the running :func:`catch_sigint`, even if
    the exception it raised was lost on the way (main thread only; nothing outside)."""
    st = _current
    if st is not None and st.interrupted and threading.current_thread() is threading.main_thread():
        st._deferred = False
        raise KeyboardInterrupt


def record() -> None:
    """Note a SIGINT that another handler took (:class:`qjulia.io.files.OutputSet` holds
    SIGINT over its renames)."""
    if _current is not None:
        _current.interrupted = True


def note_written(paths) -> None:
    """Note the paths of an output set just committed (so an interrupt after it says so)."""
    if _current is not None:
        _current.written.extend(paths)


def is_sigint_handler(h) -> bool:
    """Whether h is the handler :func:`catch_sigint` installs (it raises KeyboardInterrupt
    like Python's default one)."""
    return isinstance(getattr(h, "__self__", None), SigintState)
