"""Command line entry point: ``qjulia render|info|mesh|validate|cmap|animate|explore``. Nothing numerical lives here.

``main(argv=None) -> int``: 0 success, 1 a check failed (validate), 2 bad input,
130 interrupted (a SIGINT at any moment before the outputs are committed leaves the user's
files as they were: :mod:`qjulia.io.interrupt`). Errors are one line on stderr, never a
traceback. While it runs, the
``qjulia`` loggers write to stderr: warnings as "qjulia: warning: ...", progress phase
lines (when stderr is not a terminal and --quiet is not given) as "qjulia: ...".
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from contextlib import contextmanager

from .._version import __version__
from ..scene import SceneError
from .common import Parser, UsageError

__all__ = ["main", "command", "build_parser"]

DESCRIPTION = """Pictures and 3D-printable models of quaternion Julia sets: the 4D fractals of
q <- q^2 + c, seen as 3D slices. A scene file (TOML; examples/ has eight) says which c, how to
look at it and how to print it; options on the command line change one thing at a time.
"""

EPILOG = """start here:
  qjulia render examples/classic.toml -o classic.png      # an image of the set
  qjulia render examples/classic.toml -o new.png --c random --seed 3 --material gold
  qjulia info   examples/dust.toml                        # what kind of set a scene holds, and its size
  qjulia cmap   -o map.png                                # choose c on a map of connected and dust sets
  qjulia mesh   examples/classic.toml -o classic.3mf      # a watertight solid for a 3D printer
  qjulia validate examples/classic.toml classic.3mf       # check the solid against the image's surface
  qjulia animate examples/classic.toml -o turn.mp4 --frames 120   # a turntable (--workers N: on Dask)
  qjulia explore examples/classic.toml --open             # find a shape by looking, in the browser

'qjulia COMMAND --help' lists a command's options, each with its default. The first run
compiles the numerical kernels once (tens of CPU-seconds, said on stderr);
later runs, whatever the scene, load them from numba's cache.
"""


#: the commands in the order --help lists them
COMMANDS = ("render", "info", "mesh", "validate", "cmap", "animate", "explore")


def _command_module(name: str):
    """The module of qjulia.cli that adds command `name` (imported on demand)."""
    if name == "render":
        from . import render as m
    elif name == "info":
        from . import info as m
    elif name == "mesh":
        from . import mesh as m
    elif name == "validate":
        from . import validate as m
    elif name == "cmap":
        from . import cmap as m
    elif name == "animate":
        from . import animate as m
    else:
        from . import explore as m
    return m


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The qjulia parser. command: a name of COMMANDS to build that command's sub-parser alone
    (what a run of it parses: the other commands' modules are then not imported); None, or an
    unknown name, builds them all (--help, a usage error)."""
    p = Parser(prog="qjulia", description=DESCRIPTION, epilog=EPILOG)
    p.add_argument("--version", action="version", version=f"qjulia {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser, metavar="COMMAND",
                           title="commands")
    for name in [command] if command in COMMANDS else COMMANDS:
        getattr(_command_module(name), f"add_{name}")(sub)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """Let '--c -1,0.2,0,0' work: argparse would read '-1,...' as an option."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("--") and "=" not in a and i + 1 < len(argv):
            nxt = argv[i + 1]
            if len(nxt) > 1 and nxt[0] == "-" and (nxt[1].isdigit() or nxt[1] == "."):
                out.append(f"{a}={nxt}")
                i += 2
                continue
        out.append(a)
        i += 1
    return out


class _Lines(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        return f"qjulia: warning: {msg}" if record.levelno >= logging.WARNING else f"qjulia: {msg}"


class _Deferred(logging.Handler):
    """Holds the warnings of a command until it ends: shown after a command that ran
    (exit 0 or 1), dropped when it fails, so a failure is one line on stderr."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


@contextmanager
def _log_to_stderr():
    """The qjulia loggers to stderr for the duration, then as they were: the progress phase
    lines (qjulia.progress, INFO) at once, warnings when the command has run (yields the
    holder: :meth:`_Deferred.records`); other INFO records stay quiet."""
    logger = logging.getLogger("qjulia")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Lines())
    handler.addFilter(lambda r: r.levelno < logging.WARNING and r.name == "qjulia.progress")
    held = _Deferred()
    old = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.addHandler(held)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    try:
        yield held
    finally:
        logger.removeHandler(handler)
        logger.removeHandler(held)
        logger.setLevel(old[0])
        logger.propagate = old[1]


def _interrupted(written) -> str:
    """The line for an interrupted command: what it had written completely before the signal
    (output sets are all-or-nothing), or that it wrote nothing."""
    if not written:
        return "qjulia: interrupted; no output was written"
    names = ", ".join(str(p) for p in written[:4]) + (f" and {len(written) - 4} more" if len(written) > 4 else "")
    return f"qjulia: interrupted after writing {names} (complete); nothing else was written"


def _quiet_stdout() -> None:
    """Point stdout at the null device (its reader is gone), so that no later write or the
    interpreter's flush at exit fails again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):   # stdout with no file descriptor (a test's buffer)
        pass


def main(argv=None) -> int:
    from ..io.files import InputError, InterruptedAfterCommit, OutputError
    from ..io.interrupt import catch_sigint, check
    owns = argv is None
    if argv is None:  # the qjulia command owns its process: 512-bit vectors where the CPU has them,
        from ..fractal.numba_start import skip_optional_dependencies   # numba without scipy.linalg, cffi
        from ..fractal.simd import prefer_512_bit
        prefer_512_bit()
        skip_optional_dependencies()
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    # SIGINT recorded, and raised only where Python can carry it (qjulia.io.interrupt)
    with _log_to_stderr() as held, catch_sigint(process=owns) as sigint:
        try:
            try:
                args = build_parser(argv[0] if argv else None).parse_args(argv)
            except SystemExit as e:   # --help / --version, or argparse's usage error (it printed its line)
                return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
            rc = int(args.run(args))
            check()   # a SIGINT whose KeyboardInterrupt was lost on the way is still an interrupt
            fmt = _Lines()
            for r in held.records:
                print(fmt.format(r), file=sys.stderr)
            return rc
        except BrokenPipeError:
            # the reader of stdout went away (``qjulia ... | head -1``): the outputs were committed
            # before the lines that report them, so nothing is lost; no traceback, and no second
            # failure when the interpreter flushes stdout at exit. Status 141 (128 + SIGPIPE), what
            # a shell reports for a command that a broken pipe stops.
            _quiet_stdout()
            return 141
        except InterruptedAfterCommit as e:
            print(f"qjulia: {e} (complete: the signal came while the files were renamed into place)",
                  file=sys.stderr)
            return 130
        except KeyboardInterrupt:
            print(_interrupted(sigint.written), file=sys.stderr)
            return 130
        except (UsageError, SceneError, OutputError, InputError) as e:
            if sigint.interrupted:
                print(_interrupted(sigint.written), file=sys.stderr)
                return 130
            one_line = str(e).replace("\r", "\\r").replace("\n", "\\n")   # a path or key may hold a newline
            print(f"qjulia: error: {one_line}", file=sys.stderr)
            return 2
        except SystemExit as e:   # a library that exits inside the job: never silently, never status 0
            print(f"qjulia: error: the job was ended by a library's SystemExit({e.code!r}) before it finished",
                  file=sys.stderr)
            return e.code if isinstance(e.code, int) and e.code % 256 != 0 else 1   # (the status is code & 255)
        except Exception:
            # after a SIGINT, a failure is its echo (compiled code that met the interrupt and
            # returned a broken result: SystemError); the user asked to stop
            if sigint.interrupted:
                print(_interrupted(sigint.written), file=sys.stderr)
                return 130
            raise


def command() -> None:
    """The ``qjulia`` command (``python -m qjulia``, the console script): :func:`main` in a
    process it owns, then the exit without the interpreter's teardown (freeing every module,
    numba's and LLVM's among them: 0.15-0.2 s of a loaded 2-core host after a mesh job, once
    its outputs are committed), stdout and stderr flushed first. It exits the ordinary way
    (``sys.exit``, atexit handlers and all) where something may still need the teardown: a
    thread that is not a daemon, a child process started by multiprocessing, a profiler, tracer
    or coverage tool (``python -m cProfile -o F -m qjulia ...`` writes F after the command
    returns), or a flush that fails (a closed pipe; stdout closed at the start is None)."""
    rc = main()
    if not _bare_exit_ok():
        sys.exit(rc)
    logging.shutdown()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except Exception:   # a closed or broken stream: let the interpreter's own exit handle it
        sys.exit(rc)
    os._exit(rc & 0xFF)


def _bare_exit_ok() -> bool:
    """No thread but daemons and this one, no child process started by multiprocessing (a
    Dask LocalCluster the command closed has none left), and no profiler, tracer or coverage
    tool that writes its results at the exit."""
    if sys.getprofile() is not None or sys.gettrace() is not None or "coverage" in sys.modules:
        return False
    monitoring = getattr(sys, "monitoring", None)   # (3.12+: tools such as coverage's sys.monitoring core)
    if monitoring is not None and any(monitoring.get_tool(i) is not None for i in range(6)):
        return False
    me = threading.current_thread()
    if any(t is not me and t.is_alive() and not t.daemon for t in threading.enumerate()):
        return False
    mp = sys.modules.get("multiprocessing")
    return mp is None or not mp.active_children()
