"""Mesh encoders by extension (mesh -> bytes, pure) and the mesh writer.

Encoders take (vertices (V, 3) float32 or float64 mm, faces (F, 3) int, colors
(V, 4) uint8 or None) and return the file's bytes (a ``bytearray`` for the
binary formats: the output buffer is allocated once and filled in place, so
memory peaks from the output, not from copies); :func:`write_mesh` hands them
to the atomic writer in :mod:`qjulia.io.files`.

* STL: binary, written straight from the arrays through a numpy structured
  view (50-byte records). Positions are the float32-rounded vertices and each
  normal is computed from those float32 positions (in float64, then rounded),
  unit length, so a checker that recomputes normals (ADMesh) finds none to fix;
  a face of zero area in float32 gets the zero normal. The 80-byte header never
  starts with ``solid``.
* PLY: binary little endian, float32 x y z (+ uchar red green blue alpha), faces
  as ``list uchar int vertex_indices``; written from arrays the same way.
* OBJ: text, ``v`` lines with 6 decimals (1 nm at mm scale), 1-based ``f`` lines.
* GLB, 3MF: through trimesh's exporters (one ``Trimesh`` built with
  ``process=False``, no other rebuild).

Every encoder is deterministic: the same arrays give the same bytes.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import math

import numba as nb
import numpy as np

from ..io.files import OutputError, write_atomic

__all__ = ["MESH_FORMATS", "encode_mesh", "write_mesh", "stl_normals", "face_normals_f32"]

_CHUNK = 1 << 20   # faces per chunk of the array passes (bounds the temporaries)

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
_STL_HEADER = b"qjulia binary STL, millimetres".ljust(80, b" ")


def _trimesh(v, f, colors=None):
    import trimesh
    m = trimesh.Trimesh(vertices=v, faces=f, process=False)
    if colors is not None:
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.asarray(colors, np.uint8))
    return m


def stl_normals(tri: np.ndarray) -> np.ndarray:
    """Unit normals (K, 3) float32 of triangles tri (K, 3, 3) float32, computed in float64 from
    the float32 corners (right-hand rule: outward for outward winding); zero for zero area.
    The numpy twin of :func:`face_normals_f32`."""
    t = tri.astype(np.float64)
    e1 = t[:, 1] - t[:, 0]
    e2 = t[:, 2] - t[:, 0]
    n = np.empty_like(e1)
    n[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    n[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    n[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ln = np.sqrt(np.einsum("ij,ij->i", n, n))[:, None]
    np.divide(n, ln, out=n, where=ln > 0)
    return n.astype(np.float32)


@nb.njit(cache=True)
def _stl_normals_nb(v, f, out):  # pragma: no cover - compiled
    for i in range(f.shape[0]):
        a = f[i, 0]
        b = f[i, 1]
        c = f[i, 2]
        ax = np.float64(v[a, 0])
        ay = np.float64(v[a, 1])
        az = np.float64(v[a, 2])
        e1x = np.float64(v[b, 0]) - ax
        e1y = np.float64(v[b, 1]) - ay
        e1z = np.float64(v[b, 2]) - az
        e2x = np.float64(v[c, 0]) - ax
        e2y = np.float64(v[c, 1]) - ay
        e2z = np.float64(v[c, 2]) - az
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if ln > 0:
            nx /= ln
            ny /= ln
            nz /= ln
        out[i, 0] = nx
        out[i, 1] = ny
        out[i, 2] = nz


def face_normals_f32(v32: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The numba kernel behind the STL normals: (F, 3) float32 unit normals of the faces of
    v32 (V, 3) float32, the same numbers as :func:`stl_normals` of ``v32[f]``."""
    out = np.empty((f.shape[0], 3), np.float32)
    if f.shape[0]:
        _stl_normals_nb(np.ascontiguousarray(v32, np.float32), np.ascontiguousarray(f), out)
    return out


def _stl(v, f, colors=None) -> bytearray:
    v32 = np.ascontiguousarray(v, np.float32)
    nf = int(f.shape[0])
    out = bytearray(84 + _STL_RECORD.itemsize * nf)
    out[:80] = _STL_HEADER
    out[80:84] = np.uint32(nf).tobytes()
    rec = np.frombuffer(out, _STL_RECORD, count=nf, offset=84)
    for a in range(0, nf, _CHUNK):
        fc = f[a:a + _CHUNK]
        rec["vertices"][a:a + _CHUNK] = v32[fc]
        rec["normal"][a:a + _CHUNK] = face_normals_f32(v32, fc)
    return out


def _ply(v, f, colors=None) -> bytearray:
    nv, nf = int(v.shape[0]), int(f.shape[0])
    vfields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    props = "property float x\nproperty float y\nproperty float z\n"
    if colors is not None:
        vfields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
        props += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
    vdt = np.dtype(vfields)
    fdt = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    header = (f"ply\nformat binary_little_endian 1.0\ncomment qjulia, millimetres\nelement vertex {nv}\n{props}"
              f"element face {nf}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    out = bytearray(len(header) + vdt.itemsize * nv + fdt.itemsize * nf)
    out[:len(header)] = header
    vert = np.frombuffer(out, vdt, count=nv, offset=len(header))
    for j, k in enumerate("xyz"):
        vert[k] = v[:, j]
    if colors is not None:
        c = np.asarray(colors, np.uint8)
        for j, k in enumerate(("red", "green", "blue", "alpha")):
            vert[k] = c[:, j]
    face = np.frombuffer(out, fdt, count=nf, offset=len(header) + vdt.itemsize * nv)
    face["n"] = 3
    face["i"] = f
    return out


def _obj(v, f, colors=None) -> bytes:
    parts = [b"# qjulia, millimetres\n"]
    vv = np.asarray(v, np.float64)
    for a in range(0, vv.shape[0], _CHUNK):
        c = vv[a:a + _CHUNK]
        parts.append((("v %.6f %.6f %.6f\n" * c.shape[0]) % tuple(c.ravel().tolist())).encode())
    for a in range(0, f.shape[0], _CHUNK):
        c = np.asarray(f[a:a + _CHUNK], np.int64) + 1
        parts.append((("f %d %d %d\n" * c.shape[0]) % tuple(c.ravel().tolist())).encode())
    return b"".join(parts)


def _glb(v, f, colors=None) -> bytes:
    from trimesh.exchange.gltf import export_glb
    return export_glb(_trimesh(v, f, colors).scene())


def _3mf(v, f, colors=None) -> bytes:
    from trimesh.exchange.threemf import export_3MF
    return export_3MF(_trimesh(v, f))


MESH_FORMATS: dict[str, Callable] = {".stl": _stl, ".glb": _glb, ".3mf": _3mf, ".ply": _ply, ".obj": _obj}


def encode_mesh(ext: str, vertices, faces, colors=None) -> bytes:
    """Encode a triangle mesh for the extension ('.stl', '.glb', '.3mf', '.ply', '.obj')."""
    try:
        enc = MESH_FORMATS[ext.lower()]
    except KeyError:
        raise OutputError(f"unknown mesh extension '{ext}'; use one of {', '.join(MESH_FORMATS)}") from None
    return enc(vertices, np.asarray(faces), colors)


def write_mesh(path: str | Path, vertices, faces, colors=None) -> None:
    """Encode by the path's extension and write atomically."""
    p = Path(path)
    write_atomic(p, encode_mesh(p.suffix, vertices, faces, colors))
