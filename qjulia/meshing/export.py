"""Mesh encoders by extension (mesh -> file, pure) and the mesh writer.

Encoders take (out: a binary file object, vertices (V, 3) float32 or float64 mm, faces
(F, 3) int, colors (V, 4) uint8 or None, material: a :class:`qjulia.scene.Material` or None)
and write the file's bytes to out. STL, 3MF, PLY and OBJ are written piece by piece, one
chunk of _CHUNK faces (or vertices) at a time, so memory peaks from the mesh arrays and one
chunk, never the whole file; GLB builds its one buffer (the vertex normals need every face
first) and writes it. :func:`mesh_stream` hands an encoder to the atomic writer in
:mod:`qjulia.io.files` (the file is streamed into the output set's temporary file: an error or
Ctrl-C on the way leaves what the user had); :func:`encode_mesh` returns the same bytes in
memory.

* STL: binary, written from the arrays through numpy structured records (50 bytes each),
  a chunk at a time. Positions are the float32-rounded vertices and each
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
* GLB: written here from the arrays (glTF 2.0, one binary chunk; see :func:`_glb`). glTF
  defines metres and +Y up: the z-up millimetre vertices are converted by
  :data:`GLB_FROM_MM` ((x, y, z) mm -> (x, z, -y) / 1000 m, a proper rotation, so the
  winding stays outward; the model's front, seen from -y, faces glTF's +Z);
  :func:`glb_to_mm` is the inverse for readers. Per-vertex NORMAL (area-weighted, unit,
  outward: :func:`vertex_normals`) so viewers shade it smooth, COLOR_0 (linear) with colours,
  and a pbrMetallicRoughness material from the render look (:func:`gltf_material`); every
  bufferView has its target, so the Khronos glTF validator reports nothing at all.

The material only matters where the format has materials (GLB); the others ignore it.
Every encoder is deterministic: the same arrays give the same bytes.
"""
from __future__ import annotations

import json
import math
import sys
import zipfile
from pathlib import Path
from typing import Callable

import numba as nb
import numpy as np

from ..io.files import OutputError, OutputSet, Stream
from ..scene import MATERIALS, Material

__all__ = ["MESH_FORMATS", "COLOR_FORMATS", "STREAMED_FORMATS", "encode_mesh", "mesh_stream", "write_mesh", "stl_normals", "face_normals_f32", "stl_records",
           "GLB_FROM_MM", "glb_to_mm", "vertex_normals", "gltf_material", "MATERIAL_FORMATS"]

_CHUNK = 1 << 20   # faces per chunk of the array passes (bounds the temporaries)

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
_STL_HEADER = b"qjulia binary STL, millimetres".ljust(80, b" ")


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


@nb.njit(cache=True, inline="always")
def _normal64(v, a, b, c):  # pragma: no cover - compiled
    """Unit normal (nx, ny, nz) float64 of the triangle (a, b, c) of v (V, 3) float32, computed
    in float64 from the float32 corners (right-hand rule); (0, 0, 0) for zero area."""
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
    return nx, ny, nz


@nb.njit(cache=True)
def _stl_normals_nb(v, f, out):  # pragma: no cover - compiled
    for i in range(f.shape[0]):
        nx, ny, nz = _normal64(v, f[i, 0], f[i, 1], f[i, 2])
        out[i, 0] = nx
        out[i, 1] = ny
        out[i, 2] = nz


@nb.njit(cache=True, nogil=True)
def _stl_records_nb(v, f, out):  # pragma: no cover - compiled
    """The binary STL records of faces f (K, 3) of v (V, 3) float32 into out (K, 50) uint8:
    the normal of :func:`_stl_normals_nb`, the three corners, a zero attribute (little-endian
    float32, as numpy's "<f4" on this machine's byte order: see :func:`stl_records`)."""
    rec = np.empty(12, np.float32)
    raw = rec.view(np.uint8)
    for i in range(f.shape[0]):
        nx, ny, nz = _normal64(v, f[i, 0], f[i, 1], f[i, 2])
        rec[0] = nx
        rec[1] = ny
        rec[2] = nz
        for k in range(3):
            w = f[i, k]
            rec[3 + 3 * k] = v[w, 0]
            rec[4 + 3 * k] = v[w, 1]
            rec[5 + 3 * k] = v[w, 2]
        for j in range(48):
            out[i, j] = raw[j]
        out[i, 48] = 0
        out[i, 49] = 0


def stl_records(v32: np.ndarray, f: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Binary STL records (K,) of dtype _STL_RECORD (normal, three corners, attribute 0) of
    the faces f (K, 3) int of v32 (V, 3) float32, into out when given: one numba pass, the
    same bytes as filling the fields with :func:`stl_normals` of ``v32[f]`` (its numpy
    twin, which the tests hold it to). Face indices must lie in 0..V-1 (not checked here)."""
    if out is not None and (out.dtype != _STL_RECORD or out.ndim != 1 or out.shape[0] < f.shape[0]):
        raise ValueError(f"stl_records: out must be at least {f.shape[0]} records of _STL_RECORD")
    rec = np.empty(f.shape[0], _STL_RECORD) if out is None else out[:f.shape[0]]
    if f.shape[0]:
        if sys.byteorder != "little":   # the kernel writes the machine's float32 bytes
            rec["normal"] = face_normals_f32(v32, f)
            rec["vertices"] = v32[f]
            rec["attr"] = 0
        else:
            _stl_records_nb(np.ascontiguousarray(v32, np.float32), np.ascontiguousarray(f),
                            rec.view(np.uint8).reshape(-1, _STL_RECORD.itemsize))
    return rec


def face_normals_f32(v32: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The numba kernel behind the STL normals: (F, 3) float32 unit normals of the faces of
    v32 (V, 3) float32, the same numbers as :func:`stl_normals` of ``v32[f]``."""
    out = np.empty((f.shape[0], 3), np.float32)
    if f.shape[0]:
        _stl_normals_nb(np.ascontiguousarray(v32, np.float32), np.ascontiguousarray(f), out)
    return out


def _stl(out, v, f, colors=None, material=None) -> None:
    v32 = np.ascontiguousarray(v, np.float32)
    nf = int(f.shape[0])
    if nf and (f.min() < 0 or f.max() >= v32.shape[0]):
        raise IndexError(f"STL: a face names a vertex outside 0..{v32.shape[0] - 1}")
    out.write(_STL_HEADER + np.uint32(nf).tobytes())
    k = min(nf, _STL_CHUNK)
    bufs = [np.empty(k, _STL_RECORD) for _ in range(1 if nf <= _STL_CHUNK else 2)]
    write_chunks(out, nf, _STL_CHUNK, lambda a, b, i: stl_records(v32, f[a:b], bufs[i]).data)   # (indices checked above)


#: faces per chunk of the STL writer's records (13 MB): two buffers, one written while the other fills
_STL_CHUNK = 1 << 18


def write_chunks(out, n: int, chunk: int, fill: Callable) -> None:
    """Write items 0..n-1 to the binary file out a chunk at a time, in order: fill(a, b, i) gives
    the bytes of items a..b-1 (a buffer-protocol object) made in buffer i (0 or 1, alternating);
    each chunk's write runs on a thread of its own while the next chunk fills (file writes
    and hashing release the GIL, as do nogil kernels), so buffer i is filled again only after
    its last write has finished. An exception in a write is raised here; on any exception the
    pending write is waited for first, so nothing reaches out afterwards."""
    import threading
    pending: threading.Thread | None = None
    failed: list = []

    def write(data):
        try:
            out.write(data)
        except BaseException as e:   # raised in the calling thread
            failed.append(e)

    try:
        for j, a in enumerate(range(0, n, chunk)):
            data = fill(a, min(a + chunk, n), j % 2)
            if pending is not None:
                pending.join()
                pending = None
                if failed:
                    raise failed[0]
            pending = threading.Thread(target=write, args=(data,), name="qjulia-write", daemon=True)
            pending.start()
    finally:
        if pending is not None:
            pending.join()
    if failed:
        raise failed[0]


def _ply(out, v, f, colors=None, material=None) -> None:
    nv, nf = int(v.shape[0]), int(f.shape[0])
    vfields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    props = "property float x\nproperty float y\nproperty float z\n"
    if colors is not None:
        vfields += [("red", "u1"), ("green", "u1"), ("blue", "u1"), ("alpha", "u1")]
        props += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
        colors = np.asarray(colors, np.uint8)
    vdt = np.dtype(vfields)
    fdt = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    out.write((f"ply\nformat binary_little_endian 1.0\ncomment qjulia, millimetres\nelement vertex {nv}\n{props}"
               f"element face {nf}\nproperty list uchar int vertex_indices\nend_header\n").encode())
    for a in range(0, nv, _CHUNK):
        vc = v[a:a + _CHUNK]
        vert = np.empty(vc.shape[0], vdt)
        for j, k in enumerate("xyz"):
            vert[k] = vc[:, j]
        if colors is not None:
            for j, k in enumerate(("red", "green", "blue", "alpha")):
                vert[k] = colors[a:a + _CHUNK, j]
        out.write(vert.data)
    for a in range(0, nf, _CHUNK):
        fc = f[a:a + _CHUNK]
        face = np.empty(fc.shape[0], fdt)
        face["n"] = 3
        face["i"] = fc
        out.write(face.data)


def _rows(fmt: str, a: np.ndarray):
    """fmt % row for every row of a (N, k), as bytes, one piece per chunk of rows (bounds the
    temporaries); a format of k ``%d`` and no other conversion, with integer rows, through
    :func:`int_rows`, and one of k ``%.9g`` with float rows through :func:`g9_pieces` (the
    same bytes)."""
    ints = ((a.dtype.kind == "i" or (a.dtype.kind == "u" and a.dtype.itemsize < 8))   # (int64 holds them)
            and fmt.count("%") == fmt.count("%d") == a.shape[1])
    if a.dtype.kind == "f" and fmt.count("%") == fmt.count("%.9g") == a.shape[1]:
        yield from g9_pieces(fmt, a)   # (pieces of _TEXT_ROWS rows)
    elif ints:
        for i in range(0, a.shape[0], _TEXT_ROWS):
            yield int_rows(fmt, a[i:i + _TEXT_ROWS])
    else:
        for i in range(0, a.shape[0], _CHUNK):
            yield _py_rows(fmt, a[i:i + _CHUNK])


def _py_rows(fmt: str, a: np.ndarray) -> bytes:
    """Python's formatting of fmt % row for every row of a (N, k): the twin of the numba row
    writers."""
    return ((fmt * a.shape[0]) % tuple(a.ravel().tolist())).encode()


#: powers of five (uint64) of the %.9g writer's exact arithmetic
_POW5 = np.array([5 ** i for i in range(18)], np.uint64)
#: |x| of a float the %.9g writer takes, and zero: the exact products stay under 2^64 unsigned
#: (the numerator reaches 2^63.47 at 1e-9, k = 17: past it, or in int64, they overflow)
G9_RANGE = (1e-9, 1e15)


@nb.njit(cache=True, inline="always")
def _g9_digits(bits):  # pragma: no cover - compiled
    """(q, e): |x| for x the float64 of bits (uint64; a float32 value, in G9_RANGE) rounded to
    9 significant digits, half to even, as the integer q in [1e8, 1e9) and the decimal
    exponent e (|x| ~ q * 10^(e - 8)), from the exact value m * 2^E of x:
    q = round(m * 2^E * 10^(8 - e)) in uint64 arithmetic (a shift where 10^(8 - e) leaves
    only a power of two to divide by)."""
    E = np.int64((bits >> np.uint64(52)) & np.uint64(0x7FF)) - 1075
    m = (bits & np.uint64(0xFFFFFFFFFFFFF)) | np.uint64(1 << 52)   # a normal float64: 53 bits
    e = ((E + 52) * 78913) >> 18         # floor(log10 |x|), or one less (78913 / 2^18 ~ log10 2)
    m >>= np.uint64(29)                  # a float32 value: its low 29 bits are zero, 24 are left
    E += 29
    for _ in range(4):
        e = min(max(e, -9), 14)          # G9_RANGE's exponents: the products stay in 64 bits
        k = 8 - e
        twos = E + k
        num = m * _POW5[k] if k >= 0 else m
        den = np.uint64(1) if k >= 0 else _POW5[-k]
        if twos >= 0:
            num <<= np.uint64(twos)
        else:
            den <<= np.uint64(-twos)
        if k >= 0:                       # den a power of two: a shift
            q = num >> np.uint64(max(-twos, 0))
        else:
            q = num // den
        if q >= np.uint64(1000000000):
            e += 1
        elif q < np.uint64(100000000):
            e -= 1
        else:
            break
    r = num - q * den                    # den <= 2^40 here: r + r does not overflow
    if r + r > den or (r + r == den and q & np.uint64(1) == np.uint64(1)):
        q += np.uint64(1)
        if q == np.uint64(1000000000):   # a guard: no float32 is within 5e-10 of a power of ten
            q = np.uint64(100000000)
            e += 1
    return q, e


@nb.njit(cache=True, inline="always")
def _g9_put(bits, out, p):  # pragma: no cover - compiled
    """Write '%.9g' % x (C's %g: 9 significant digits, style f when -4 <= exponent < 9, else
    style e with a sign and at least two exponent digits; trailing zeros and a bare point
    dropped) at out[p:] (uint8) for x the float64 of bits (uint64); returns the position after
    it. x a float32 value, 0 or in G9_RANGE."""
    if bits >> np.uint64(63):
        out[p] = 45   # "-"
        p += 1
    if bits << np.uint64(1) == np.uint64(0):   # +-0
        out[p] = 48
        return p + 1
    q, e = _g9_digits(bits)
    nd = 9
    while nd > 1 and q % np.uint64(10) == np.uint64(0):   # trailing zeros go (a bare point too)
        q //= np.uint64(10)
        nd -= 1
    if -4 <= e < 9:
        if e < 0:                       # 0.000ddd
            out[p] = 48
            out[p + 1] = 46
            for i in range(-e - 1):
                out[p + 2 + i] = 48
            p += 1 - e
            point = -1
            n = nd
        elif nd <= e + 1:               # ddd000
            for i in range(nd, e + 1):
                out[p + i] = 48
            point = -1
            n = nd
            nd = e + 1
        else:                           # ddd.ddd
            point = e + 1
            n = nd + 1
    else:                               # d.ddde+XX
        point = 1 if nd > 1 else -1
        n = nd + 1 if nd > 1 else 1
    for i in range(n - 1, -1, -1):      # the digits of q, right to left, around the point
        if i == point:
            out[p + i] = 46
        else:
            out[p + i] = np.uint8(np.uint64(48) + q % np.uint64(10))
            q //= np.uint64(10)
    p += nd if point < 0 else nd + 1
    if -4 <= e < 9:
        return p
    out[p] = 101   # "e"
    out[p + 1] = 45 if e < 0 else 43
    a = -e if e < 0 else e
    out[p + 2] = np.uint8(48 + a // 10)
    out[p + 3] = np.uint8(48 + a % 10)
    return p + 4


@nb.njit(cache=True, inline="always")
def _put_literal(out, p, lit, cut, j):  # pragma: no cover - compiled
    """Copy the literal piece j (lit[cut[j]:cut[j + 1]]) to out[p:]; the position after it."""
    for q in range(cut[j], cut[j + 1]):
        out[p] = lit[q]
        p += 1
    return p


@nb.njit(cache=True)
def _g9_rows_nb(a, lit, cut):  # pragma: no cover - compiled
    """The bytes (uint8) of every row of a (N, k) uint64, the bits of float64 values, written '%.9g' between the literal
    pieces lit[cut[j]:cut[j + 1]] (k + 1 pieces, uint8), as :func:`_int_rows_nb` does for
    integers; one pass into a buffer of the longest text (15 bytes a number), then cut."""
    n, k = a.shape
    out = np.empty(n * ((cut[k + 1] - cut[0]) + 15 * k), np.uint8)
    p = 0
    for r in range(n):
        for j in range(k + 1):
            p = _put_literal(out, p, lit, cut, j)
            if j < k:
                p = _g9_put(a[r, j], out, p)
    return out[:p]


def _literals(fmt: str, conv: str, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The literal pieces of a format of k conversions conv (and no other): their bytes (uint8)
    and their cuts (int64, k + 2); ValueError for any other format."""
    parts = fmt.split(conv)
    if "%" in fmt.replace(conv, "") or len(parts) != k + 1:
        raise ValueError(f"{fmt!r} is not one {conv} per column of {k}, with literals")
    return (np.frombuffer("".join(parts).encode("ascii"), np.uint8),
            np.cumsum([0] + [len(x) for x in parts]).astype(np.int64))


def g9_pieces(fmt: str, a: np.ndarray):
    """``((fmt * N) % tuple(a.ravel())).encode()`` for a format of k ``%.9g`` (ASCII, no other
    conversion) and float rows a (N, k), in pieces (bytes, in order) of at most
    :data:`_TEXT_ROWS` rows: the same bytes, from a numba pass (:func:`_g9_rows_nb`: exact
    integer arithmetic on each float's binary value, rounding half to even as C does). A row
    with a value outside :data:`G9_RANGE` (and not 0), not finite, or one float32 does not hold
    exactly (the exact products need at most 24 bits) goes through Python's formatting
    (:func:`_py_rows`, the twin the tests hold it to); the rows around it do not."""
    if a.dtype.kind != "f" or a.ndim != 2:
        raise ValueError(f"g9_rows: float rows (N, k), got {a.dtype} shaped {a.shape}")
    lit, cut = _literals(fmt, "%.9g", a.shape[1])
    for i in range(0, a.shape[0], _TEXT_ROWS):
        c = np.ascontiguousarray(a[i:i + _TEXT_ROWS], np.float64)
        m = np.abs(c)
        with np.errstate(invalid="ignore"):   # (NaN and inf rows are Python's)
            ok = ((((m >= G9_RANGE[0]) & (m < G9_RANGE[1])) | (c == 0)) & (c.astype(np.float32) == c)).all(axis=1)
        if ok.all():
            yield _g9_rows_nb(c.view(np.uint64), lit, cut).tobytes()
            continue
        edge = np.flatnonzero(np.diff(ok.astype(np.int8))) + 1   # runs of rows of one kind
        for r0, r1 in zip(np.concatenate([[0], edge]), np.concatenate([edge, [c.shape[0]]])):
            run = c[r0:r1]
            yield _g9_rows_nb(run.view(np.uint64), lit, cut).tobytes() if ok[r0] else _py_rows(fmt, run)


def g9_rows(fmt: str, a: np.ndarray) -> bytes:
    """:func:`g9_pieces` joined: the bytes of fmt % row for every row of a (N, k)."""
    return b"".join(g9_pieces(fmt, a))


#: rows of one :func:`_g9_rows_nb` or :func:`_int_rows_nb` call (about 10 MB of text)
_TEXT_ROWS = 1 << 17


@nb.njit(cache=True)
def _int_rows_nb(a, lit, cut):  # pragma: no cover - compiled
    """The bytes (uint8) of every row of a (N, k) int64 written in decimal between the
    literal pieces lit[cut[j]:cut[j + 1]] (k + 1 pieces, uint8): piece 0, a[r, 0], piece 1,
    ..., a[r, k - 1], piece k. Two passes: the length, then the digits, right to left."""
    n, k = a.shape
    size = n * (cut[k + 1] - cut[0])
    for r in range(n):
        for j in range(k):
            x = a[r, j]
            u = np.uint64(x) if x >= 0 else np.uint64(-(x + 1)) + np.uint64(1)
            size += 1 if x < 0 else 0
            d = 1
            while u >= np.uint64(10):
                u //= np.uint64(10)
                d += 1
            size += d
    out = np.empty(size, np.uint8)
    p = 0
    for r in range(n):
        for j in range(k + 1):
            p = _put_literal(out, p, lit, cut, j)
            if j == k:
                break
            x = a[r, j]
            u = np.uint64(x) if x >= 0 else np.uint64(-(x + 1)) + np.uint64(1)
            if x < 0:
                out[p] = 45   # "-"
                p += 1
            d = 1
            w = u
            while w >= np.uint64(10):
                w //= np.uint64(10)
                d += 1
            for q in range(d - 1, -1, -1):
                out[p + q] = np.uint8(np.uint64(48) + u % np.uint64(10))
                u //= np.uint64(10)
            p += d
    return out


def int_rows(fmt: str, a: np.ndarray) -> bytes:
    """``((fmt * N) % tuple(a.ravel())).encode()`` for a format of k ``%d`` (ASCII, no other
    conversion; ``%%`` not supported) and integer rows a (N, k): the same bytes, from one
    numba pass (:func:`_int_rows_nb`) instead of Python's formatting; the Python expression is
    its twin, which the tests hold it to."""
    if a.dtype.kind not in "iu" or (a.dtype.kind == "u" and a.dtype.itemsize == 8 and a.size and a.max() >= 2 ** 63):
        raise ValueError(f"int_rows: integers that int64 holds, got {a.dtype}")
    a = np.ascontiguousarray(a, np.int64)
    if a.ndim != 2:
        raise ValueError(f"int_rows: {fmt!r} is not one %d per column of rows shaped {a.shape}, with literals")
    lit, cut = _literals(fmt, "%d", a.shape[1])
    return _int_rows_nb(a, lit, cut).tobytes() if a.shape[0] else b""


def _obj(out, v, f, colors=None, material=None) -> None:
    out.write(b"# qjulia, millimetres\n")
    for piece in _rows("v %.6f %.6f %.6f\n", v):   # a chunk at a time (float32 rows print as float64)
        out.write(piece)
    for a in range(0, f.shape[0], _CHUNK):
        for piece in _rows("f %d %d %d\n", np.asarray(f[a:a + _CHUNK], np.int64) + 1):
            out.write(piece)


#: (3, 3) float64: glTF vertex (metres, +Y up) = GLB_FROM_MM @ vertex (millimetres, +Z up)
GLB_FROM_MM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]) / 1000.0

_GL_FLOAT, _GL_UNSIGNED_SHORT, _GL_UNSIGNED_INT = 5126, 5123, 5125
_GL_ARRAY_BUFFER, _GL_ELEMENT_ARRAY_BUFFER = 34962, 34963     # bufferView.target: vertex data, indices
_GLB_MAGIC, _GLB_JSON, _GLB_BIN = 0x46546C67, 0x4E4F534A, 0x004E4942   # "glTF", "JSON", "BIN\0"


def glb_to_mm(v_gltf: np.ndarray) -> np.ndarray:
    """The inverse of :data:`GLB_FROM_MM`: glTF vertices (N, 3) in metres, +Y up, to the
    z-up millimetre frame of the other formats ((N, 3) float64)."""
    return np.asarray(v_gltf, np.float64) @ np.linalg.inv(GLB_FROM_MM).T


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (V, 3) float64, unit length, of the mesh v (V, 3), f (F, 3)
    in v's own frame: at each vertex the sum of its faces' cross products (b - a) x (c - a)
    (twice the face area times its unit normal, right-hand rule: outward for an outward
    winding), normalised. A vertex whose sum is zero (on no face, or whose faces cancel)
    gets +Y, the glTF up axis, so every normal stays unit length. Computed in float64."""
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int64)
    nv = v.shape[0]
    acc = np.zeros((nv, 3))
    for a in range(0, f.shape[0], _CHUNK):
        fc = f[a:a + _CHUNK]
        p0 = v[fc[:, 0]]
        n = np.cross(v[fc[:, 1]] - p0, v[fc[:, 2]] - p0)
        idx = fc.T.ravel()                                   # corner 0 of every face, then 1, then 2
        for j in range(3):
            acc[:, j] += np.bincount(idx, weights=np.tile(n[:, j], 3), minlength=nv)
    ln = np.sqrt(np.einsum("ij,ij->i", acc, acc))
    ok = ln > 0
    acc[ok] /= ln[ok, None]
    acc[~ok] = (0.0, 1.0, 0.0)
    return acc


def gltf_material(look: Material | None = None, *, name: str | None = None, colored: bool = False) -> dict:
    """The glTF 2.0 material (a JSON object) of a render material (:class:`qjulia.scene.Material`;
    None: the default, ``MATERIALS["classic"]``): a pbrMetallicRoughness whose

    * baseColorFactor is the look's linear RGB base_color (clipped to [0, 1], as glTF requires)
      with alpha 1 (opaque), or white when colored (the vertex colours COLOR_0, which glTF multiplies by this factor, are the colour);
    * metallicFactor is the look's metal (0 = dielectric, 1 = metal; gold's 0.8);
    * roughnessFactor is (2 / (shininess + 2)) ** (1/4), the Blinn-Phong exponent mapped to
      glTF's roughness through the usual lobe equivalence alpha^2 = 2 / (shininess + 2)
      (Walter et al. 2007) and glTF's alpha = roughness^2: shininess 8 (chalk) gives 0.67,
      40 (classic, gold) 0.47, 120 (porcelain) 0.36.

    name: the material's name in the file (default: the look's key in MATERIALS, else
    "qjulia": a look with the scene's own colour keys applied is no preset). The backdrop, rim, ambient and palette terms of the look have no glTF
    counterpart and are left out; the closed, outward mesh needs no doubleSided."""
    if look is None:
        look = MATERIALS["classic"]
    if name is None:
        name = next((k for k, m in MATERIALS.items() if m == look), "qjulia")
    base = [1.0, 1.0, 1.0, 1.0] if colored else [*(min(max(float(x), 0.0), 1.0) for x in look.base_color), 1.0]
    rough = (2.0 / (float(look.shininess) + 2.0)) ** 0.25
    return {"name": name, "pbrMetallicRoughness": {
        "baseColorFactor": base, "metallicFactor": min(max(float(look.metal), 0.0), 1.0),
        "roughnessFactor": round(min(max(rough, 0.0), 1.0), 6)}}


def _glb(out, v, f, colors=None, material=None) -> None:
    """GLB 2.0 from the arrays: one buffer of tightly packed, non-interleaved views (each
    4-byte aligned: every element is 12, 8 or 4 bytes), each with its target (ARRAY_BUFFER
    for POSITION, NORMAL, COLOR_0; ELEMENT_ARRAY_BUFFER for the indices):

    * POSITION float32 VEC3, metres +Y up (:data:`GLB_FROM_MM`), accessor min / max the exact
      float32 bounds;
    * NORMAL float32 VEC3 unit, :func:`vertex_normals` of those float32 positions (outward);
    * COLOR_0 (with colors) unsigned short normalized VEC4, linear as glTF defines it: the
      display (gamma 2.2) uint8 colours c written as (c / 255) ** 2.2 (alpha as is);
    * indices uint32 SCALAR, triangles;
    * one material, :func:`gltf_material` of material (a :class:`qjulia.scene.Material`).

    One node, one scene, no transforms. The output buffer is allocated once, filled and written
    in one piece (the vertex normals need every face first: GLB does not stream)."""
    from .._version import __version__
    vg = (np.asarray(v, np.float64) @ GLB_FROM_MM.T).astype(np.float32)
    fi = np.ascontiguousarray(f, np.uint32)
    nv, nf = int(vg.shape[0]), int(fi.shape[0])
    if nv == 0 or nf == 0:
        raise ValueError("GLB: a mesh needs at least one vertex and one face")
    normals = vertex_normals(vg, fi).astype(np.float32)
    arrays = [vg, normals]
    if colors is not None:
        c = np.asarray(colors, np.uint8).reshape(-1, 4)
        if c.shape[0] != nv:
            raise ValueError(f"colors: expected one RGBA row per vertex ({nv}), got {c.shape[0]}")
        lin = np.empty((nv, 4), np.uint16)
        lin[:, :3] = np.rint((c[:, :3] / 255.0) ** 2.2 * 65535.0)
        lin[:, 3] = c[:, 3].astype(np.uint16) * 257              # 255 -> 65535
        arrays.append(lin)
    arrays.append(fi.reshape(-1))
    views, accessors, offset = [], [], 0
    for a in arrays:
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": a.nbytes,
                      "target": _GL_ELEMENT_ARRAY_BUFFER if a.ndim == 1 else _GL_ARRAY_BUFFER})
        offset += a.nbytes                                       # a multiple of 4: the next view stays aligned
    accessors.append({"bufferView": 0, "componentType": _GL_FLOAT, "count": nv, "type": "VEC3",
                      "min": [float(x) for x in vg.min(axis=0)], "max": [float(x) for x in vg.max(axis=0)]})
    accessors.append({"bufferView": 1, "componentType": _GL_FLOAT, "count": nv, "type": "VEC3"})
    attributes = {"POSITION": 0, "NORMAL": 1}
    if colors is not None:
        accessors.append({"bufferView": 2, "componentType": _GL_UNSIGNED_SHORT, "normalized": True, "count": nv,
                          "type": "VEC4"})
        attributes["COLOR_0"] = 2
    accessors.append({"bufferView": len(arrays) - 1, "componentType": _GL_UNSIGNED_INT, "count": 3 * nf,
                      "type": "SCALAR"})
    doc = {"asset": {"version": "2.0", "generator": f"qjulia {__version__}"},
           "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0, "name": "qjulia"}],
           "meshes": [{"name": "qjulia", "primitives": [{"attributes": attributes, "indices": len(arrays) - 1,
                                                         "material": 0, "mode": 4}]}],
           "materials": [gltf_material(material, colored=colors is not None)],
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": offset}]}
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)                                 # the JSON chunk pads with spaces
    total = 12 + 8 + len(js) + 8 + offset                       # offset is a multiple of 4: no BIN padding
    buf = bytearray(total)
    buf[:12] = np.array([_GLB_MAGIC, 2, total], "<u4").tobytes()
    buf[12:20] = np.array([len(js), _GLB_JSON], "<u4").tobytes()
    buf[20:20 + len(js)] = js
    b = 20 + len(js)
    buf[b:b + 8] = np.array([offset, _GLB_BIN], "<u4").tobytes()
    b += 8
    for a, view in zip(arrays, views):
        o = b + view["byteOffset"]
        np.frombuffer(buf, a.dtype.newbyteorder("<"), count=a.size, offset=o).reshape(a.shape)[...] = a
    out.write(buf)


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


def _3mf_model(v, f, colors=None):
    """The 3D/3dmodel.model part, in pieces (bytes): one mesh object (id 1; colour group id 2
    when colored)."""
    v64 = np.ascontiguousarray(v, np.float32)   # printed as the float32 values, exactly
    fi = np.asarray(f)
    if colors is not None:
        c = np.asarray(colors, np.uint8).reshape(-1, 4)
        if c.shape[0] != v64.shape[0]:
            raise ValueError(f"colors: expected one RGBA row per vertex ({v64.shape[0]}), got {c.shape[0]}")
    yield (f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xml:lang="en-US" '
           f'xmlns="{_NS_CORE}"' + (f' xmlns:m="{_NS_MAT}"' if colors is not None else "") + '>\n'
           '<metadata name="Application">qjulia</metadata>\n<resources>\n').encode()
    if colors is not None:
        yield b'<m:colorgroup id="2">\n'
        for a in range(0, c.shape[0], _CHUNK):
            yield from _rows('<m:color color="#%02X%02X%02X%02X"/>\n', c[a:a + _CHUNK].astype(np.int64))
        yield b'</m:colorgroup>\n<object id="1" type="model" pid="2" pindex="0">\n<mesh>\n<vertices>\n'
    else:
        yield b'<object id="1" type="model">\n<mesh>\n<vertices>\n'
    for a in range(0, v64.shape[0], _CHUNK):
        yield from _rows('<vertex x="%.9g" y="%.9g" z="%.9g"/>\n', v64[a:a + _CHUNK].astype(np.float64))
    yield b"</vertices>\n<triangles>\n"
    for a in range(0, fi.shape[0], _CHUNK):
        fc = np.asarray(fi[a:a + _CHUNK], np.int64)
        if colors is not None:
            yield from _rows('<triangle v1="%d" v2="%d" v3="%d" pid="2" p1="%d" p2="%d" p3="%d"/>\n',
                             np.concatenate([fc, fc], 1))
        else:
            yield from _rows('<triangle v1="%d" v2="%d" v3="%d"/>\n', fc)
    yield (b'</triangles>\n</mesh>\n</object>\n</resources>\n<build>\n<item objectid="1"/>\n</build>\n'
           b'</model>\n')


def _zip_info(name: str) -> zipfile.ZipInfo:
    zi = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))   # fixed: the same bytes every time
    zi.compress_type = zipfile.ZIP_DEFLATED
    zi.external_attr = 0o644 << 16
    return zi


#: the deflate level of the 3MF model entry, ISA-L's (python-isal: levels 0-3); 2 writes a
#: 2 M-face model 14x faster than zlib's level 6 for 1.2x its bytes
_3MF_ISAL_LEVEL = 2


#: bytes the 3MF deflater takes at a time: its output depends on the text only, never on the
#: pieces the writer hands it (ISA-L's stream depends on the sizes of its inputs)
_DEFLATE_BLOCK = 1 << 20


class _Deflater:
    """A raw-deflate compressor (compress / flush, as zlib's compressobj) for the 3MF model
    entry: ISA-L's (:data:`_3MF_ISAL_LEVEL`; the zip format's own deflate, read by every zip
    reader), fed blocks of exactly :data:`_DEFLATE_BLOCK` bytes (the last one shorter) whatever
    the pieces written (pieces of _TEXT_ROWS rows: a few MB), so the same text gives the same
    bytes."""

    def __init__(self, isal_zlib):
        self._c = isal_zlib.compressobj(_3MF_ISAL_LEVEL, isal_zlib.DEFLATED, -15)
        self._buf = bytearray()

    def compress(self, data) -> bytes:
        self._buf += data
        n = len(self._buf) // _DEFLATE_BLOCK * _DEFLATE_BLOCK
        if not n:
            return b""
        with memoryview(self._buf) as mv:
            out = b"".join(self._c.compress(mv[i:i + _DEFLATE_BLOCK]) for i in range(0, n, _DEFLATE_BLOCK))
        del self._buf[:n]
        return out

    def flush(self) -> bytes:
        out = self._c.compress(bytes(self._buf)) + self._c.flush()
        self._buf = bytearray()
        return out


def _deflater() -> _Deflater | None:
    """The 3MF model entry's compressor, or None where python-isal cannot be imported (an
    install that predates the dependency): zipfile's own zlib at level 6 then."""
    try:
        from isal import isal_zlib
    except ImportError:
        return None
    return _Deflater(isal_zlib)


def _3mf(out, v, f, colors=None, material=None) -> None:
    """The OPC package, the model entry deflated piece by piece by ISA-L (:class:`_Deflater`;
    zlib's level 6 without python-isal or on a Python whose zipfile has no ``_compressor`` to
    replace; zip64 when its text may pass 4 GiB: at most _3MF_VERTEX_BYTES per vertex and
    _3MF_FACE_BYTES per triangle)."""
    with zipfile.ZipFile(out, "w") as z:
        for name, data in (("[Content_Types].xml", _3MF_CONTENT_TYPES), ("_rels/.rels", _3MF_RELS)):
            z.writestr(_zip_info(name), data, compresslevel=6)
        zi = _zip_info("3D/3dmodel.model")
        zi._compresslevel = 6     # what writestr(..., compresslevel=6) sets
        bound = 512 + _3MF_VERTEX_BYTES * int(v.shape[0]) + _3MF_FACE_BYTES * int(f.shape[0])
        with z.open(zi, "w", force_zip64=bound > zipfile.ZIP64_LIMIT / 1.05) as dest:
            d = _deflater()
            if d is not None and hasattr(dest, "_compressor"):   # zipfile's entry writer (3.9-3.14)
                dest._compressor = d   # deflates through it; it still writes the CRC, sizes, headers
            for piece in _3mf_model(v, f, colors):
                dest.write(piece)


#: the longest 3MF line of a vertex (three %.9g, with a colour entry) and of a triangle (six
#: indices), bytes
_3MF_VERTEX_BYTES = 30 + 3 * 16 + 30
_3MF_FACE_BYTES = 60 + 6 * 11


MESH_FORMATS: dict[str, Callable] = {".stl": _stl, ".glb": _glb, ".3mf": _3mf, ".ply": _ply, ".obj": _obj}
#: the formats that carry vertex colours (STL and OBJ have no colour the slicers read)
COLOR_FORMATS = (".glb", ".3mf", ".ply")
#: the formats that carry a material (the render look; the others ignore encode_mesh's material)
MATERIAL_FORMATS = (".glb",)


#: the formats written piece by piece (:func:`mesh_stream`: memory bounded by a chunk of
#: _CHUNK faces, not the file); GLB is built in one buffer (its vertex normals need every face)
STREAMED_FORMATS = (".stl", ".3mf", ".ply", ".obj")


def _encoder(ext: str) -> Callable:
    try:
        return MESH_FORMATS[ext.lower()]
    except KeyError:
        raise OutputError(f"unknown mesh extension '{ext}'; use one of {', '.join(MESH_FORMATS)}") from None


def mesh_stream(ext: str, vertices, faces, colors=None, *, material: Material | None = None) -> Stream:
    """The file of :func:`encode_mesh` as a :class:`qjulia.io.files.Stream`: written into the
    output set's temporary file piece by piece (STREAMED_FORMATS: a chunk of faces at a time;
    GLB in one buffer) when the set commits."""
    enc = _encoder(ext)
    f = np.asarray(faces)
    return Stream(lambda out: enc(out, vertices, f, colors, material))


def encode_mesh(ext: str, vertices, faces, colors=None, *, material: Material | None = None) -> bytes:
    """Encode a triangle mesh for the extension ('.stl', '.glb', '.3mf', '.ply', '.obj', any case):
    vertices (V, 3) mm z up, faces (F, 3) int outward, colors (V, 4) uint8 display RGBA or None,
    material the render look (:class:`qjulia.scene.Material`; None: classic) for the formats
    with materials (GLB: :func:`gltf_material`); the others ignore it. The whole file in
    memory: :func:`mesh_stream` writes the same bytes piece by piece."""
    import io
    buf = io.BytesIO()
    mesh_stream(ext, vertices, faces, colors, material=material).write(buf)
    return buf.getvalue()


def write_mesh(path: str | Path, vertices, faces, colors=None, *, material: Material | None = None) -> None:
    """Encode by the path's extension (:func:`mesh_stream`) and write atomically, piece by piece."""
    p = Path(path)
    tx = OutputSet()
    tx.add(p, mesh_stream(p.suffix, vertices, faces, colors, material=material))
    tx.commit()
