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
* 3MF: written here from the arrays (3MF core specification 1.3, the OPC package
  of ``[Content_Types].xml``, ``_rels/.rels`` and ``3D/3dmodel.model``), each
  namespace declared once on ``<model>``, unit millimetre, one mesh object and one
  build item, so lib3mf reads it in strict mode. Vertices are the float32 values
  printed with 9 significant digits (a float32 round trip is exact). Colours go
  into one ``<m:colorgroup>`` of the Materials and Properties extension (one sRGB
  ``#RRGGBBAA`` entry per vertex, each triangle's ``p1 p2 p3`` naming its corners'
  entries (with the group's ``pid`` on every triangle: lib3mf ignores ``p1`` without
  it), the object's ``pid``/``pindex`` the group), optional for consumers
  (not in ``requiredextensions``). Zip entries have fixed timestamps.
* GLB: glTF 2.0 defines metres and +Y up: the z-up millimetre vertices are
  converted by :data:`GLB_FROM_MM` ((x, y, z) mm -> (x, z, -y) / 1000 m, a proper
  rotation, so the winding stays outward; the model's front, seen from -y, faces
  glTF's +Z) and written through trimesh's exporter (one ``Trimesh`` built with
  ``process=False``); :func:`glb_to_mm` is the inverse for readers.

Every encoder is deterministic: the same arrays give the same bytes.
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import Callable

import numba as nb
import numpy as np

from ..io.files import OutputError, write_atomic

__all__ = ["MESH_FORMATS", "COLOR_FORMATS", "encode_mesh", "write_mesh", "stl_normals", "face_normals_f32",
           "GLB_FROM_MM", "glb_to_mm"]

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


def _rows(fmt: str, a: np.ndarray) -> list[bytes]:
    """fmt % row for every row of a (chunked: bounds the temporaries), as bytes."""
    out = []
    for i in range(0, a.shape[0], _CHUNK):
        c = a[i:i + _CHUNK]
        out.append(((fmt * c.shape[0]) % tuple(c.ravel().tolist())).encode())
    return out


def _obj(v, f, colors=None) -> bytes:
    parts = [b"# qjulia, millimetres\n"]
    parts += _rows("v %.6f %.6f %.6f\n", np.asarray(v, np.float64))
    parts += _rows("f %d %d %d\n", np.asarray(f, np.int64) + 1)
    return b"".join(parts)


#: (3, 3) float64: glTF vertex (metres, +Y up) = GLB_FROM_MM @ vertex (millimetres, +Z up)
GLB_FROM_MM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]) / 1000.0


def glb_to_mm(v_gltf: np.ndarray) -> np.ndarray:
    """The inverse of :data:`GLB_FROM_MM`: glTF vertices (N, 3) in metres, +Y up, to the
    z-up millimetre frame of the other formats ((N, 3) float64)."""
    return np.asarray(v_gltf, np.float64) @ np.linalg.inv(GLB_FROM_MM).T


def _glb(v, f, colors=None) -> bytes:
    from trimesh.exchange.gltf import export_glb
    vg = np.asarray(v, np.float64) @ GLB_FROM_MM.T
    return export_glb(_trimesh(vg, f, colors).scene())


_NS_CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
_NS_MAT = "http://schemas.microsoft.com/3dmanufacturing/material/2015/02"
_3MF_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    '</Types>\n').encode()
_3MF_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    '</Relationships>\n').encode()


def _3mf_model(v, f, colors=None) -> bytes:
    """The 3D/3dmodel.model part: one mesh object (id 1; colour group id 2 when colored)."""
    v64 = np.ascontiguousarray(v, np.float32).astype(np.float64)   # the float32 values, printed exactly
    fi = np.asarray(f, np.int64)
    head = (f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xml:lang="en-US" '
            f'xmlns="{_NS_CORE}"' + (f' xmlns:m="{_NS_MAT}"' if colors is not None else "") + '>\n'
            '<metadata name="Application">qjulia</metadata>\n<resources>\n')
    parts = [head.encode()]
    if colors is not None:
        c = np.asarray(colors, np.uint8).reshape(-1, 4).astype(np.int64)
        if c.shape[0] != v64.shape[0]:
            raise ValueError(f"colors: expected one RGBA row per vertex ({v64.shape[0]}), got {c.shape[0]}")
        parts.append(b'<m:colorgroup id="2">\n')
        parts += _rows('<m:color color="#%02X%02X%02X%02X"/>\n', c)
        parts.append(b'</m:colorgroup>\n<object id="1" type="model" pid="2" pindex="0">\n<mesh>\n<vertices>\n')
    else:
        parts.append(b'<object id="1" type="model">\n<mesh>\n<vertices>\n')
    parts += _rows('<vertex x="%.9g" y="%.9g" z="%.9g"/>\n', v64)
    parts.append(b"</vertices>\n<triangles>\n")
    if colors is not None:
        parts += _rows('<triangle v1="%d" v2="%d" v3="%d" pid="2" p1="%d" p2="%d" p3="%d"/>\n', np.concatenate([fi, fi], 1))
    else:
        parts += _rows('<triangle v1="%d" v2="%d" v3="%d"/>\n', fi)
    parts.append(b'</triangles>\n</mesh>\n</object>\n</resources>\n<build>\n<item objectid="1"/>\n</build>\n'
                 b'</model>\n')
    return b"".join(parts)


def _zip_entry(z: zipfile.ZipFile, name: str, data: bytes) -> None:
    zi = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))   # fixed: the same bytes every time
    zi.compress_type = zipfile.ZIP_DEFLATED
    zi.external_attr = 0o644 << 16
    z.writestr(zi, data, compresslevel=6)


def _3mf(v, f, colors=None) -> bytes:
    import io
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        _zip_entry(z, "[Content_Types].xml", _3MF_CONTENT_TYPES)
        _zip_entry(z, "_rels/.rels", _3MF_RELS)
        _zip_entry(z, "3D/3dmodel.model", _3mf_model(v, f, colors))
    return buf.getvalue()


MESH_FORMATS: dict[str, Callable] = {".stl": _stl, ".glb": _glb, ".3mf": _3mf, ".ply": _ply, ".obj": _obj}
#: the formats that carry vertex colours (STL and OBJ have no colour the slicers read)
COLOR_FORMATS = (".glb", ".3mf", ".ply")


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
