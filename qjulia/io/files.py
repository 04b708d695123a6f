"""The single file-writing funnel and output-path checks.

:func:`write_atomic` is the only function in qjulia that creates output files:
it writes a temporary file next to the target and renames it into place, so a
failed or interrupted run never leaves a partial file and never clobbers the
file the user already had.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["OutputError", "check_output_path", "write_atomic", "write_json"]


class OutputError(ValueError):
    """The output path cannot be written (one-line message)."""


def check_output_path(path: str | Path, allowed: tuple[str, ...] | None = None) -> Path:
    """Validate an output path before any work: known extension, existing writable directory."""
    p = Path(path)
    if allowed is not None and p.suffix.lower() not in allowed:
        raise OutputError(f"{path}: unknown output extension '{p.suffix}'; use one of {', '.join(allowed)}")
    d = p.parent if str(p.parent) else Path(".")
    if not d.is_dir():
        raise OutputError(f"{path}: output directory '{d}' does not exist")
    if not os.access(d, os.W_OK):
        raise OutputError(f"{path}: output directory '{d}' is not writable")
    if p.is_dir():
        raise OutputError(f"{path}: is a directory")
    return p


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write bytes to path atomically (temp file in the same directory + rename)."""
    p = Path(path)
    try:
        mode = p.stat().st_mode & 0o7777  # keep an existing file's permissions
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".part", dir=str(p.parent) or ".")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def write_json(path: str | Path, obj) -> None:
    """Atomically write obj as indented JSON (numpy scalars converted)."""
    write_atomic(path, (json.dumps(obj, indent=2, default=_jsonable) + "\n").encode())


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
