"""qjulia.io.interrupt's finaliser rule: once a SIGINT has arrived inside catch_sigint, an
exception raised in a finaliser (llvmlite's OutputString, half-built when the signal lands
inside numba's compiler, fails in its __del__) is not reported; before the signal, and outside,
the previous sys.unraisablehook reports it as usual. A command that owns its process
(process=True) keeps the rule until it exits, since objects are also freed after the block."""
import signal
import sys

import pytest

from qjulia.io.interrupt import catch_sigint


@pytest.fixture(autouse=True)
def python_sigint_handler():
    """These tests are about Python's own SIGINT handler: a suite started in the background
    (SIGINT ignored), or a handler another test left, would make catch_sigint stand aside
    (test_another_handler_is_left_alone) and these tests fail for the harness's sake."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


class _Broken:
    def __del__(self):
        raise AttributeError("half-built")


def _drop():
    _Broken()          # freed at once: its __del__ raises into sys.unraisablehook


def test_finaliser_errors_are_silent_only_after_a_sigint(monkeypatch):
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(type(u.exc_value)))
    with catch_sigint() as st:
        _drop()
        assert seen == [AttributeError], "before a SIGINT a finaliser error is reported"
        st.interrupted = True
        _drop()
        assert seen == [AttributeError], "after a SIGINT it is dropped"
    _drop()
    assert seen == [AttributeError, AttributeError], "outside the block the old hook is back"


def test_a_process_owner_stays_silent_after_an_interrupt(monkeypatch):
    seen = []
    hook = lambda u: seen.append(u)   # noqa: E731
    monkeypatch.setattr(sys, "unraisablehook", hook)
    with catch_sigint(process=True) as st:
        st.interrupted = True
    _drop()
    assert seen == [] and sys.unraisablehook is not hook


def test_a_process_owner_without_a_sigint_restores_the_hook(monkeypatch):
    hook = lambda u: None   # noqa: E731
    monkeypatch.setattr(sys, "unraisablehook", hook)
    with catch_sigint(process=True):
        assert sys.unraisablehook is not hook
    assert sys.unraisablehook is hook


def test_another_handler_is_left_alone(monkeypatch):
    """Where SIGINT is ignored (a background job), catch_sigint changes no hook and records nothing."""
    hook = lambda u: None   # noqa: E731
    monkeypatch.setattr(sys, "unraisablehook", hook)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with catch_sigint(process=True) as st:
        assert sys.unraisablehook is hook and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    assert sys.unraisablehook is hook and not st.interrupted
