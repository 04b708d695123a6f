"""Command line entry point: ``qjulia render|info|mesh|validate``. Nothing numerical lives here.

``main(argv=None) -> int``: 0 success, 1 a check failed (validate), 2 bad input,
130 interrupted. Errors are one line on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import logging
import sys

from .._version import __version__
from ..scene import SceneError
from . import info, mesh, render, validate
from .common import Parser, UsageError

__all__ = ["main", "build_parser"]

DESCRIPTION = """Pictures and printable meshes of quaternion Julia sets (q <- q^2 + c).

examples:
  qjulia render examples/classic.toml -o classic.png      # a sphere-traced image
  qjulia info   examples/dust.toml                        # R(c), dust or connected, bounds
  qjulia mesh   examples/classic.toml -o classic.3mf      # a watertight mesh for printing
  qjulia validate examples/classic.toml classic.3mf       # the mesh against the ray-marched surface
"""


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="qjulia", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"qjulia {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    render.add_render(sub)
    info.add_info(sub)
    mesh.add_mesh(sub)
    validate.add_validate(sub)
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


class _CompileNote(logging.Handler):
    """The compile phase on stderr ('qjulia: compiling the numba kernels ...'), written to
    the sys.stderr of the moment."""

    def emit(self, record):
        print(f"qjulia: {record.getMessage()}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    from ..io.files import OutputError
    if argv is None:  # the qjulia command owns its process: 512-bit vectors where the CPU has them
        from ..fractal.simd import prefer_512_bit
        prefer_512_bit()
    note = logging.getLogger("qjulia.compile")  # the first run's kernel compile is a visible phase
    if not any(isinstance(h, _CompileNote) for h in note.handlers):
        note.addHandler(_CompileNote())
        note.setLevel(logging.INFO)
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = build_parser().parse_args(argv)
        return int(args.run(args))
    except (UsageError, SceneError, OutputError) as e:
        print(f"qjulia: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qjulia: interrupted; no output was written", file=sys.stderr)
        return 130
    except SystemExit as e:  # --help / --version
        return int(e.code or 0)


