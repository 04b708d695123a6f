"""Mesh encoders by extension (mesh -> bytes, pure) and the mesh writer.

Encoders take (vertices (V, 3) float64 mm, faces (F, 3) int, colors (V, 4)
uint8 or None) and return the file's bytes; :func:`write_mesh` hands them to
the atomic writer in :mod:`qjulia.io.files`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from ..io.files import OutputError, write_atomic

__all__ = ["MESH_FORMATS", "encode_mesh", "write_mesh"]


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
