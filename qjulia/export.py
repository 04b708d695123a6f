"""Encoders by extension (mesh -> bytes, pure) and the single file-writing funnel.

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
from typing import Callable

import numpy as np

__all__ = ["write_atomic", "check_output_path", "MESH_FORMATS", "encode_mesh", "write_mesh",
           "write_json"]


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


# ----------------------------------------------------------------------------
# mesh encoders: (vertices (V, 3) float64 mm, faces (F, 3) int, colors (V, 4) uint8 or None) -> bytes

def _trimesh(v, f, colors=None):
    import trimesh
    m = trimesh.Trimesh(vertices=np.asarray(v, np.float64), faces=np.asarray(f, np.int64), process=False)
    if colors is not None:
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.asarray(colors, np.uint8))
    return m


def _stl(v, f, colors=None) -> bytes:
    from trimesh.exchange.stl import export_stl
    return export_stl(_trimesh(v, f))


def _glb(v, f, colors=None) -> bytes:
    from trimesh.exchange.gltf import export_glb
    return export_glb(_trimesh(v, f, colors).scene())


def _3mf(v, f, colors=None) -> bytes:
    from trimesh.exchange.threemf import export_3MF
    return export_3MF(_trimesh(v, f))


def _ply(v, f, colors=None) -> bytes:
    from trimesh.exchange.ply import export_ply
    return export_ply(_trimesh(v, f, colors), encoding="binary")


def _obj(v, f, colors=None) -> bytes:
    from trimesh.exchange.obj import export_obj
    return export_obj(_trimesh(v, f), include_normals=False, include_color=False,
                      include_texture=False).encode()


MESH_FORMATS: dict[str, Callable] = {".stl": _stl, ".glb": _glb, ".3mf": _3mf, ".ply": _ply, ".obj": _obj}


def encode_mesh(ext: str, vertices, faces, colors=None) -> bytes:
    """Encode a triangle mesh for the extension ('.stl', '.glb', '.3mf', '.ply', '.obj')."""
    try:
        enc = MESH_FORMATS[ext.lower()]
    except KeyError:
        raise OutputError(f"unknown mesh extension '{ext}'; use one of {', '.join(MESH_FORMATS)}") from None
    return enc(vertices, faces, colors)


def write_mesh(path: str | Path, vertices, faces, colors=None) -> None:
    """Encode by the path's extension and write atomically."""
    p = Path(path)
    write_atomic(p, encode_mesh(p.suffix, vertices, faces, colors))
