"""Quadric-error edge collapse (Garland-Heckbert) that keeps a closed 2-manifold closed.

Why our own: no maintained library is both fast and manifold-safe on these meshes
(examples/classic.toml, resolution 512, 1.99 M raw faces, to half the faces, on the
2-core machine under load, issue #11):

* pymeshlab's quadric collapse (the reference engine, :func:`qjulia.meshing.repair.simplify`):
  23.5 s per pass (about 200 s at resolution 1024), topology preserved;
* ``fast_simplification`` (FQMS): 1.8 s and ``pyfqmr``: 2.6 s, but both leave about 19
  non-manifold and 38 misoriented edges (no link condition);
* meshoptimizer: its error is not a maximum, and it left non-manifold edges.

The algorithm follows Forstmann's "fast quadric mesh simplification" sweeps: every sweep
visits the live triangles in index order and collapses each edge whose quadric cost is
below the sweep's threshold; a triangle touched by a collapse is skipped for the rest of
that sweep; the threshold rises geometrically from sweep to sweep up to ``max_cost``.
Each collapse must pass

* the link condition (the two end vertices share exactly the two opposite vertices of
  the edge's triangles, and the pair is not a tetrahedron): no non-manifold edge or
  vertex appears and the genus is kept (Dey et al., "Topology preserving edge
  contraction", 1999);
* a normal guard: no moved triangle turns its normal by more than ``acos(min_cos)``;
* a quality guard: no moved triangle gets a quality 4 sqrt(3) area / (sum of squared
  edge lengths) below ``min_quality`` unless it was worse before;
* the locks: an edge with a locked end is never collapsed (a locked vertex keeps its
  position and its edges; vertices on boundary edges are always locked, so an open
  piece such as a brick keeps its boundary exactly).

Quadrics are unit-weighted face planes (Q = sum over the raw faces around a vertex of
(n . x + d)^2): the cost of a collapse, sqrt(cost) in the mesh's units, bounds the
distance of the new vertex from every raw plane it absorbed. The new vertex minimises
the quadric plus ``REG`` x trace / 3 times the squared distance to the edge's midpoint
(a unique point in flat and creased regions, where the quadric alone is singular).

Everything runs in one thread in a fixed order: the same input gives the same bytes, with
any number of numba threads. Numpy twins of the small kernels (face quadrics, the
placement and cost, the link condition, the guards) are :func:`face_quadrics_np`,
:func:`placement_np`, :func:`link_ok_np` and :func:`guards_ok_np`; the tests hold the
kernels equal to them.

Meshes: vertices (V, 3) float64, faces (F, 3) int32, counter-clockwise seen from outside.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .arrays import extent
from .distance import _face_cross, _pt_tri_d2

__all__ = ["SimplifySettings", "simplify_qem", "face_quadrics_np", "placement_np", "link_ok_np", "guards_ok_np",
           "boundary_vertices", "REG"]

#: weight of the pull towards the edge midpoint, relative to the quadric's trace / 3
REG = 1e-3


@dataclass(frozen=True)
class SimplifySettings:
    """Options of :func:`simplify_qem`.

    max_cost: largest quadric cost of a collapse, in squared units of the vertices (inf:
    stop at target_faces only). target_faces: stop once at most this many faces are left
    (0: no face target). min_cos: smallest cosine between a moved triangle's normal before
    and after the move. min_quality: the quality floor (0 equilateral-free, 1 equilateral).
    sweeps: number of sweeps of the rising threshold; first: the first sweep's threshold
    as a fraction of max_cost (or, without max_cost, of the mean squared edge length);
    extra: sweeps at the final threshold after the schedule (stopped early when a sweep
    collapses nothing)."""
    max_cost: float = math.inf
    target_faces: int = 0
    min_cos: float = 0.5
    min_quality: float = 0.05
    min_cos0: float = 0.0
    max_dist: float = math.inf
    sweeps: int = 10
    first: float = 1e-4
    extra: int = 4


# ----------------------------------------------------------------------------
# small kernels (numba) with numpy twins

@nb.njit(cache=True, error_model="numpy")
def _face_quadrics_nb(v, f, Q):  # pragma: no cover - compiled
    """Add each face's unit plane quadric to its three vertices (Q (V, 10) += ...)."""
    for t in range(f.shape[0]):
        a = f[t, 0]
        nx, ny, nz = _face_cross(v, f, t)
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if ln == 0.0:
            continue
        nx /= ln
        ny /= ln
        nz /= ln
        d = -(nx * v[a, 0] + ny * v[a, 1] + nz * v[a, 2])
        for k in range(3):
            i = f[t, k]
            Q[i, 0] += nx * nx
            Q[i, 1] += nx * ny
            Q[i, 2] += nx * nz
            Q[i, 3] += ny * ny
            Q[i, 4] += ny * nz
            Q[i, 5] += nz * nz
            Q[i, 6] += nx * d
            Q[i, 7] += ny * d
            Q[i, 8] += nz * d
            Q[i, 9] += d * d


def face_quadrics_np(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """numpy twin of the quadric kernel: (V, 10) float64 per vertex, the sum over its faces
    of the unit plane quadric (n n^T, d n, d^2) stored as (a00 a01 a02 a11 a12 a22 b0 b1 b2 c),
    n the unit outward normal, d = -n . a. Zero-area faces add nothing."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 0
    n = n[ok] / ln[ok, None]
    d = -(n * a[ok]).sum(axis=1)
    q = np.stack([n[:, 0] * n[:, 0], n[:, 0] * n[:, 1], n[:, 0] * n[:, 2], n[:, 1] * n[:, 1], n[:, 1] * n[:, 2],
                  n[:, 2] * n[:, 2], n[:, 0] * d, n[:, 1] * d, n[:, 2] * d, d * d], axis=1)
    Q = np.zeros((v.shape[0], 10))
    for k in range(3):
        np.add.at(Q, f[ok, k], q)
    return Q


@nb.njit(cache=True, error_model="numpy")
def _place(q0, q1, q2, q3, q4, q5, q6, q7, q8, q9, mx, my, mz):  # pragma: no cover - compiled
    """The point minimising the quadric (q0..q9) + REG * trace/3 * |x - m|^2 and the quadric's
    cost there (clamped at 0): (x, y, z, cost). Scalars only (no array arguments: numba
    calls with arrays cost tens of ns each)."""
    lam = REG * (q0 + q3 + q5) / 3.0 + 1e-300
    a00 = q0 + lam
    a11 = q3 + lam
    a22 = q5 + lam
    r0 = lam * mx - q6
    r1 = lam * my - q7
    r2 = lam * mz - q8
    c00 = a11 * a22 - q4 * q4
    c01 = q2 * q4 - q1 * a22
    c02 = q1 * q4 - q2 * a11
    det = a00 * c00 + q1 * c01 + q2 * c02
    if det > 0.0 and det < np.inf:
        c11 = a00 * a22 - q2 * q2
        c12 = q1 * q2 - a00 * q4
        c22 = a00 * a11 - q1 * q1
        x = (c00 * r0 + c01 * r1 + c02 * r2) / det
        y = (c01 * r0 + c11 * r1 + c12 * r2) / det
        z = (c02 * r0 + c12 * r1 + c22 * r2) / det
    else:
        x = mx
        y = my
        z = mz
    e = (q0 * x * x + 2.0 * q1 * x * y + 2.0 * q2 * x * z + q3 * y * y + 2.0 * q4 * y * z
         + q5 * z * z + 2.0 * (q6 * x + q7 * y + q8 * z) + q9)
    return x, y, z, (e if e > 0.0 else 0.0)


@nb.njit(cache=True, error_model="numpy")
def _edge_place(Q, vp, i, j):  # pragma: no cover - compiled
    """:func:`_place` for the edge (i, j): its summed quadrics, its midpoint as the fallback;
    (x, y, z, cost)."""
    return _place(Q[i, 0] + Q[j, 0], Q[i, 1] + Q[j, 1], Q[i, 2] + Q[j, 2], Q[i, 3] + Q[j, 3], Q[i, 4] + Q[j, 4],
                  Q[i, 5] + Q[j, 5], Q[i, 6] + Q[j, 6], Q[i, 7] + Q[j, 7], Q[i, 8] + Q[j, 8], Q[i, 9] + Q[j, 9],
                  0.5 * (vp[i, 0] + vp[j, 0]), 0.5 * (vp[i, 1] + vp[j, 1]), 0.5 * (vp[i, 2] + vp[j, 2]))


@nb.njit(cache=True, error_model="numpy")
def _placement_nb(q, m, out, cost):  # pragma: no cover - compiled
    """The placement of each row of q (N, 10) with midpoints m (N, 3): out (N, 3), cost (N,)."""
    for i in range(q.shape[0]):
        x, y, z, e = _place(q[i, 0], q[i, 1], q[i, 2], q[i, 3], q[i, 4], q[i, 5], q[i, 6], q[i, 7], q[i, 8],
                            q[i, 9], m[i, 0], m[i, 1], m[i, 2])
        out[i, 0] = x
        out[i, 1] = y
        out[i, 2] = z
        cost[i] = e


def placement_np(q: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """numpy twin of the placement: for quadrics q (N, 10) and midpoints m (N, 3), the points
    (N, 3) minimising q + REG * trace/3 * |x - m|^2 and their quadric costs (N,) (>= 0)."""
    q = np.asarray(q, np.float64)
    lam = REG * (q[:, 0] + q[:, 3] + q[:, 5]) / 3.0 + 1e-300
    A = np.empty((q.shape[0], 3, 3))
    A[:, 0, 0], A[:, 0, 1], A[:, 0, 2] = q[:, 0] + lam, q[:, 1], q[:, 2]
    A[:, 1, 0], A[:, 1, 1], A[:, 1, 2] = q[:, 1], q[:, 3] + lam, q[:, 4]
    A[:, 2, 0], A[:, 2, 1], A[:, 2, 2] = q[:, 2], q[:, 4], q[:, 5] + lam
    r = lam[:, None] * m - q[:, 6:9]
    det = np.linalg.det(A)
    x = np.array(m, np.float64, copy=True)
    ok = (det > 0) & np.isfinite(det)
    if ok.any():
        x[ok] = np.linalg.solve(A[ok], r[ok][..., None])[..., 0]
    X, Y, Z = x[:, 0], x[:, 1], x[:, 2]
    e = (q[:, 0] * X * X + 2 * q[:, 1] * X * Y + 2 * q[:, 2] * X * Z + q[:, 3] * Y * Y + 2 * q[:, 4] * Y * Z
         + q[:, 5] * Z * Z + 2 * (q[:, 6] * X + q[:, 7] * Y + q[:, 8] * Z) + q[:, 9])
    return x, np.maximum(e, 0.0)


@nb.njit(cache=True, error_model="numpy")
def _tri_shape(ax, ay, az, bx, by, bz, cx, cy, cz):  # pragma: no cover - compiled
    """(unit normal x, y, z, quality 4 sqrt(3) area / sum of squared edges) of a triangle;
    (0, 0, 0, 0) when degenerate."""
    e1x = bx - ax
    e1y = by - ay
    e1z = bz - az
    e2x = cx - ax
    e2y = cy - ay
    e2z = cz - az
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    ln = math.sqrt(nx * nx + ny * ny + nz * nz)
    s = (e1x * e1x + e1y * e1y + e1z * e1z + e2x * e2x + e2y * e2y + e2z * e2z
         + (cx - bx) ** 2 + (cy - by) ** 2 + (cz - bz) ** 2)
    if ln == 0.0 or s == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    return nx / ln, ny / ln, nz / ln, 2.0 * math.sqrt(3.0) * ln / s   # area = ln / 2


def _shape_np(a, b, c):
    n = np.cross(b - a, c - a)
    ln = np.linalg.norm(n, axis=-1)
    s = ((b - a) ** 2).sum(-1) + ((c - a) ** 2).sum(-1) + ((c - b) ** 2).sum(-1)
    ok = (ln > 0) & (s > 0)
    nu = np.where(ok[..., None], n / np.where(ok, ln, 1.0)[..., None], 0.0)
    return nu, np.where(ok, 2.0 * math.sqrt(3.0) * ln / np.where(s > 0, s, 1.0), 0.0)


def guards_ok_np(v: np.ndarray, f: np.ndarray, i0: int, i1: int, p: np.ndarray, *, min_cos: float,
                 min_quality: float) -> bool:
    """numpy twin of the normal and quality guards of collapsing the edge (i0, i1) to p:
    every face with exactly one of i0, i1 moved to p keeps its normal within acos(min_cos)
    and a non-zero area, and its quality >= min_quality unless it was lower before."""
    f = np.asarray(f)
    has0, has1 = (f == i0).any(axis=1), (f == i1).any(axis=1)
    moved = f[has0 ^ has1]
    a, b, c = v[moved[:, 0]], v[moved[:, 1]], v[moved[:, 2]]
    n0, q0 = _shape_np(a, b, c)
    w = v.copy()
    w[i0] = p
    w[i1] = p
    n1, q1 = _shape_np(w[moved[:, 0]], w[moved[:, 1]], w[moved[:, 2]])
    if (q1 == 0).any():
        return False
    if ((n0 * n1).sum(axis=1) < min_cos).any():
        return False
    return not ((q1 < min_quality) & (q1 < q0)).any()


def link_ok_np(f: np.ndarray, i0: int, i1: int) -> bool:
    """numpy twin of the link condition for the edge (i0, i1) of a closed manifold: the
    vertices adjacent to both are exactly two, and the two ends are not both of degree 3
    (a tetrahedron)."""
    f = np.asarray(f)
    n0 = set(f[(f == i0).any(axis=1)].ravel().tolist()) - {i0}
    n1 = set(f[(f == i1).any(axis=1)].ravel().tolist()) - {i1}
    if len(n0 & n1) != 2:
        return False
    return not (len(n0) == 3 and len(n1) == 3)


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(V, 3) float64 unit area-weighted vertex normals (zero for unused vertices)."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros((v.shape[0], 3))
    for k in range(3):
        np.add.at(out, f[:, k], n)
    ln = np.linalg.norm(out, axis=1)
    out[ln > 0] /= ln[ln > 0, None]
    return out


def boundary_vertices(f: np.ndarray, nv: int) -> np.ndarray:
    """(V,) bool: vertices on an edge that only one face uses (the boundary of an open piece)."""
    s = f.astype(np.int64).ravel()
    d = np.roll(f.astype(np.int64), -1, axis=1).ravel()
    key = np.minimum(s, d) * nv + np.maximum(s, d)
    u, cnt = np.unique(key, return_counts=True)
    once = u[cnt == 1]
    out = np.zeros(nv, bool)
    out[once // nv] = True
    out[once % nv] = True
    return out


# ----------------------------------------------------------------------------
# the collapse loop

@nb.njit(cache=True, error_model="numpy")
def _set_normal(t, tri, vp, tn):  # pragma: no cover - compiled
    """tn[t] = the unit normal of triangle t ((0, 0, 0) when degenerate)."""
    a = tri[t, 0]
    b = tri[t, 1]
    c = tri[t, 2]
    nx, ny, nz, _ = _tri_shape(vp[a, 0], vp[a, 1], vp[a, 2], vp[b, 0], vp[b, 1], vp[b, 2],
                               vp[c, 0], vp[c, 1], vp[c, 2])
    tn[t, 0] = nx
    tn[t, 1] = ny
    tn[t, 2] = nz


@nb.njit(cache=True, error_model="numpy")
def _update_tris(ts, lo, hi, tri, Q, vp, vlock, terr, tn, tdirty, dirty):  # pragma: no cover - compiled
    """Normals and edge costs of the triangles ts[lo:hi] (terr[t, j]: edge tri[t, j] ->
    tri[t, j+1], inf when an end is locked; terr[t, 3] their minimum); tdirty[t] = dirty."""
    for r in range(lo, hi):
        t = ts[r]
        _set_normal(t, tri, vp, tn)
        m = np.inf
        for j in range(3):
            i0 = tri[t, j]
            i1 = tri[t, (j + 1) % 3]
            e = np.inf
            if vlock[i0] == 0 and vlock[i1] == 0:
                e = _edge_place(Q, vp, i0, i1)[3]
            terr[t, j] = e
            if e < m:
                m = e
        terr[t, 3] = m
        tdirty[t] = dirty


@nb.njit(cache=True, error_model="numpy")
def _compact_refs(tri, tdead, nv, tstart, tcount, rt, rv):  # pragma: no cover - compiled
    for i in range(nv):
        tcount[i] = 0
    for t in range(tri.shape[0]):
        if tdead[t] != 0:
            continue
        for j in range(3):
            tcount[tri[t, j]] += 1
    s = 0
    for i in range(nv):
        tstart[i] = s
        s += tcount[i]
        tcount[i] = 0
    for t in range(tri.shape[0]):
        if tdead[t] != 0:
            continue
        for j in range(3):
            i = tri[t, j]
            k = tstart[i] + tcount[i]
            rt[k] = t
            rv[k] = j
            tcount[i] += 1
    return s


@nb.njit(cache=True, error_model="numpy")
def _link_ok(tri, tdead, tstart, tcount, rt, mark, stamp, i0, i1):  # pragma: no cover - compiled
    """Link condition on the live fans of i0 and i1 (mark: (V,) int64 scratch, stamp fresh)."""
    deg0 = 0
    for r in range(tstart[i0], tstart[i0] + tcount[i0]):
        t = rt[r]
        if tdead[t] != 0:
            continue
        deg0 += 1
        for j in range(3):
            w = tri[t, j]
            if w != i0:
                mark[w] = stamp
    common = 0
    deg1 = 0
    for r in range(tstart[i1], tstart[i1] + tcount[i1]):
        t = rt[r]
        if tdead[t] != 0:
            continue
        deg1 += 1
        for j in range(3):
            w = tri[t, j]
            if w != i1 and mark[w] == stamp:
                mark[w] = stamp + 1
                common += 1
    if common != 2:
        return False
    return not (deg0 == 3 and deg1 == 3)


@nb.njit(cache=True, error_model="numpy")
def _fan_ok(tri, tdead, tstart, tcount, rt, rv, vp, tn, vn, i, other, px, py, pz, min_cos, min_q, min_cos0):  # pragma: no cover
    """Guards for moving vertex i to p: every live face of i without `other`."""
    for r in range(tstart[i], tstart[i] + tcount[i]):
        t = rt[r]
        if tdead[t] != 0:
            continue
        j = rv[r]
        a = tri[t, (j + 1) % 3]
        b = tri[t, (j + 2) % 3]
        if a == other or b == other:
            continue
        nx, ny, nz, q1 = _tri_shape(px, py, pz, vp[a, 0], vp[a, 1], vp[a, 2], vp[b, 0], vp[b, 1], vp[b, 2])
        if q1 == 0.0:
            return 1
        if nx * tn[t, 0] + ny * tn[t, 1] + nz * tn[t, 2] < min_cos:
            return 2
        if (nx * vn[a, 0] + ny * vn[a, 1] + nz * vn[a, 2] < min_cos0
                or nx * vn[b, 0] + ny * vn[b, 1] + nz * vn[b, 2] < min_cos0
                or nx * vn[i, 0] + ny * vn[i, 1] + nz * vn[i, 2] < min_cos0
                or nx * vn[other, 0] + ny * vn[other, 1] + nz * vn[other, 2] < min_cos0):
            return 2
        if q1 < min_q:
            q0 = _tri_shape(vp[i, 0], vp[i, 1], vp[i, 2], vp[a, 0], vp[a, 1], vp[a, 2], vp[b, 0], vp[b, 1],
                            vp[b, 2])[3]
            if q1 < q0:
                return 3
    return 0


@nb.njit(cache=True, error_model="numpy")
def _near_ok(tri, tdead, tstart, tcount, rt, rv, vp, vraw, i0, i1, px, py, pz, max_d2):  # pragma: no cover
    """The raw positions of i0 and i1 within sqrt(max_d2) of the fan the collapse makes (the
    live faces of i0 and i1 without the edge's two, the end moved to p; the point p itself
    when it is near enough)."""
    b0 = (vraw[i0, 0] - px) ** 2 + (vraw[i0, 1] - py) ** 2 + (vraw[i0, 2] - pz) ** 2
    b1 = (vraw[i1, 0] - px) ** 2 + (vraw[i1, 1] - py) ** 2 + (vraw[i1, 2] - pz) ** 2
    for side in range(2):
        i = i0 if side == 0 else i1
        other = i1 if side == 0 else i0
        for r in range(tstart[i], tstart[i] + tcount[i]):
            if b0 <= max_d2 and b1 <= max_d2:
                return True
            t = rt[r]
            if tdead[t] != 0:
                continue
            j = rv[r]
            a = tri[t, (j + 1) % 3]
            b = tri[t, (j + 2) % 3]
            if a == other or b == other:
                continue
            if b0 > max_d2:
                b0 = min(b0, _pt_tri_d2(vraw[i0, 0], vraw[i0, 1], vraw[i0, 2], px, py, pz, vp[a, 0], vp[a, 1],
                                        vp[a, 2], vp[b, 0], vp[b, 1], vp[b, 2]))
            if b1 > max_d2:
                b1 = min(b1, _pt_tri_d2(vraw[i1, 0], vraw[i1, 1], vraw[i1, 2], px, py, pz, vp[a, 0], vp[a, 1],
                                        vp[a, 2], vp[b, 0], vp[b, 1], vp[b, 2]))
    return b0 <= max_d2 and b1 <= max_d2


@nb.njit(cache=True, error_model="numpy")
def _update_fan(i0, ts, lo, hi, tri, Q, vp, vlock, terr, tn, tdirty, mark, stamp, ecache):  # pragma: no cover
    """After a collapse into i0: normals and edge costs of its faces ts[lo:hi], the cost of
    each edge (i0, w) computed once (ecache[w] valid where mark[w] == stamp)."""
    for r in range(lo, hi):
        t = ts[r]
        _set_normal(t, tri, vp, tn)
        m = np.inf
        for j in range(3):
            u = tri[t, j]
            w = tri[t, (j + 1) % 3]
            e = terr[t, j]
            if u != i0 and w != i0:   # an edge away from i0 keeps its cost, unless refused before
                if e == np.inf and vlock[u] == 0 and vlock[w] == 0:
                    e = _edge_place(Q, vp, u, w)[3]
                    terr[t, j] = e
            else:
                o = w if u == i0 else u
                if mark[o] == stamp:
                    e = ecache[o]
                else:
                    e = np.inf
                    if vlock[i0] == 0 and vlock[o] == 0:
                        e = _edge_place(Q, vp, i0, o)[3]
                    mark[o] = stamp
                    ecache[o] = e
                terr[t, j] = e
            if e < m:
                m = e
        terr[t, 3] = m
        tdirty[t] = 1


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _collapse(vp, vraw, tri, vlock, Q, vn, max_cost, max_d2, target, min_cos, min_q, min_cos0, sweeps, first,
              extra, mean_e2):  # pragma: no cover - compiled
    """The collapse loop on one piece, in place: vp (V, 3) positions, vraw (V, 3) the raw
    positions, tri (F, 3) int32 faces, vlock (V,) uint8 (vertices on boundary edges are
    locked here too), Q (V, 10) quadrics, vn (V, 3) raw unit normals. Returns (tdead (F,)
    uint8, live faces, collapses, sweeps, rejections (5,): link, degenerate, normal,
    quality, distance; parent (V,) int32: the survivor each vertex was collapsed into)."""
    nv = vp.shape[0]
    nt = tri.shape[0]
    tdead = np.zeros(nt, np.uint8)
    tdirty = np.zeros(nt, np.uint8)
    terr = np.empty((nt, 4))
    tn = np.empty((nt, 3))
    cap = 5 * nt + 64
    rt = np.empty(cap, np.int32)
    rv = np.empty(cap, np.int8)
    tstart = np.empty(nv, np.int64)
    tcount = np.empty(nv, np.int64)
    mark = np.zeros(nv, np.int64)
    ecache = np.empty(nv)
    rej = np.zeros(5, np.int64)
    parent = np.empty(nv, np.int32)   # loops, not np.arange(..).astype (two more compiled functions)
    for i in range(nv):
        parent[i] = i
    order = np.empty(nt, np.int32)
    for t in range(nt):
        order[t] = t
    end = _compact_refs(tri, tdead, nv, tstart, tcount, rt, rv)
    _lock_boundary(tri, tstart, tcount, rt, rv, mark, vlock)
    _update_tris(order, 0, nt, tri, Q, vp, vlock, terr, tn, tdirty, 0)
    stamp = 2
    live = nt
    collapses = 0
    done_sweeps = 0
    top = max_cost if max_cost < np.inf else mean_e2
    for it in range(sweeps + extra):
        if target > 0 and live <= target:
            break
        if it < sweeps:
            thr = top * first ** (1.0 - it / max(sweeps - 1, 1))
        elif max_cost < np.inf:
            thr = top
        else:   # a face target only: keep raising
            thr = top * 2.0 ** (it - sweeps + 1)
        if thr > max_cost:
            thr = max_cost
        for t in range(nt):   # loops, not slice fills or copies (each one more compiled function)
            tdirty[t] = 0
        did = 0
        for t in range(nt):
            if tdead[t] != 0 or tdirty[t] != 0 or terr[t, 3] > thr:
                continue
            if target > 0 and live <= target:
                break
            for j in range(3):
                if terr[t, j] > thr:
                    continue
                i0 = tri[t, j]
                i1 = tri[t, (j + 1) % 3]
                stamp += 2
                g = 0
                px = py = pz = 0.0
                if not _link_ok(tri, tdead, tstart, tcount, rt, mark, stamp, i0, i1):
                    g = 5
                else:
                    px, py, pz, _ = _edge_place(Q, vp, i0, i1)
                    g = _fan_ok(tri, tdead, tstart, tcount, rt, rv, vp, tn, vn, i0, i1, px, py, pz, min_cos, min_q,
                                min_cos0)
                if g == 0:
                    g = _fan_ok(tri, tdead, tstart, tcount, rt, rv, vp, tn, vn, i1, i0, px, py, pz, min_cos, min_q,
                                min_cos0)
                if g == 0 and max_d2 < np.inf and not _near_ok(tri, tdead, tstart, tcount, rt, rv, vp, vraw, i0, i1,
                                                               px, py, pz, max_d2):
                    g = 4
                if g != 0:
                    rej[g % 5] += 1
                    # not again until a collapse touches this face
                    terr[t, j] = np.inf
                    terr[t, 3] = min(terr[t, 0], min(terr[t, 1], terr[t, 2]))
                    continue
                if end + tcount[i0] + tcount[i1] > cap:
                    end = _compact_refs(tri, tdead, nv, tstart, tcount, rt, rv)
                # collapse i1 into i0 at p: the two faces of the edge die, i1's others move to i0
                vp[i0, 0] = px
                vp[i0, 1] = py
                vp[i0, 2] = pz
                for k in range(10):
                    Q[i0, k] += Q[i1, k]
                start = end
                for r in range(tstart[i0], tstart[i0] + tcount[i0]):
                    tt = rt[r]
                    if tdead[tt] != 0:
                        continue
                    jj = rv[r]
                    if tri[tt, (jj + 1) % 3] == i1 or tri[tt, (jj + 2) % 3] == i1:
                        tdead[tt] = 1
                        live -= 1
                        continue
                    rt[end] = tt
                    rv[end] = jj
                    end += 1
                for r in range(tstart[i1], tstart[i1] + tcount[i1]):
                    tt = rt[r]
                    if tdead[tt] != 0:
                        continue
                    jj = rv[r]
                    tri[tt, jj] = i0
                    rt[end] = tt
                    rv[end] = jj
                    end += 1
                tstart[i0] = start
                tcount[i0] = end - start
                tcount[i1] = 0
                parent[i1] = i0
                stamp += 2
                _update_fan(i0, rt, start, end, tri, Q, vp, vlock, terr, tn, tdirty, mark, stamp, ecache)
                collapses += 1
                did += 1
                break
        done_sweeps += 1
        if it >= sweeps and did == 0:
            break
    for i in range(nv):   # every vertex to the survivor it was collapsed into
        r = i
        while parent[r] != r:
            r = parent[r]
        parent[i] = r
    return tdead, live, collapses, done_sweeps, rej, parent


@nb.njit(cache=True, error_model="numpy")
def _lock_boundary(tri, tstart, tcount, rt, rv, mark, vlock):  # pragma: no cover - compiled
    """vlock[i] = 1 for every vertex i with a neighbour met in only one of its faces (an
    edge used once: the boundary of an open piece). mark: (V,) scratch, left at 0."""
    nv = vlock.shape[0]
    for i in range(nv):
        for r in range(tstart[i], tstart[i] + tcount[i]):
            t = rt[r]
            j = rv[r]
            mark[tri[t, (j + 1) % 3]] += 1
            mark[tri[t, (j + 2) % 3]] += 1
        for r in range(tstart[i], tstart[i] + tcount[i]):   # the first visit sees the count
            t = rt[r]
            j = rv[r]
            for w in (tri[t, (j + 1) % 3], tri[t, (j + 2) % 3]):
                if mark[w] == 1:
                    vlock[i] = 1
                    vlock[w] = 1
                mark[w] = 0


@nb.njit(cache=True, error_model="numpy")
def _setup_nb(v, f, Q, vn):  # pragma: no cover - compiled
    """Q (V, 10) += every face's unit plane quadric at its corners; vn (V, 3): area-weighted
    unit vertex normals (zero for unused vertices)."""
    _face_quadrics_nb(v, f, Q)
    for t in range(f.shape[0]):
        nx, ny, nz = _face_cross(v, f, t)
        for k in range(3):
            vn[f[t, k], 0] += nx
            vn[f[t, k], 1] += ny
            vn[f[t, k], 2] += nz
    for i in range(vn.shape[0]):
        ln = math.sqrt(vn[i, 0] ** 2 + vn[i, 1] ** 2 + vn[i, 2] ** 2)
        if ln > 0.0:
            vn[i, 0] /= ln
            vn[i, 1] /= ln
            vn[i, 2] /= ln


@nb.njit(cache=True, error_model="numpy")
def _brick_layout(f, bid, nbricks, nv):  # pragma: no cover - compiled
    """Faces grouped by brick (bid (F,) brick of each face) with brick-local vertex ids.
    Returns (foff (B+1,), fperm (F,) the input face of each grouped face, tri (F, 3) int32
    local ids, voff (B+1,), gvid (sum V_b,) int32 the global id of each local vertex,
    shared (V,) uint8: used by faces of more than one brick)."""
    nf = f.shape[0]
    foff = np.zeros(nbricks + 1, np.int64)
    for t in range(nf):
        foff[bid[t] + 1] += 1
    for b in range(nbricks):
        foff[b + 1] += foff[b]
    fill = np.empty(nbricks, np.int64)
    for b in range(nbricks):
        fill[b] = foff[b]
    fperm = np.empty(nf, np.int64)
    for t in range(nf):
        fperm[fill[bid[t]]] = t
        fill[bid[t]] += 1
    seen = np.empty(nv, np.int64)
    owner = np.empty(nv, np.int64)
    for i in range(nv):
        seen[i] = -1
        owner[i] = -1
    shared = np.zeros(nv, np.uint8)
    voff = np.zeros(nbricks + 1, np.int64)
    for b in range(nbricks):
        for r in range(foff[b], foff[b + 1]):
            for k in range(3):
                w = f[fperm[r], k]
                if seen[w] != b:
                    seen[w] = b
                    voff[b + 1] += 1
                    if owner[w] < 0:
                        owner[w] = b
                    else:
                        shared[w] = 1
    for b in range(nbricks):
        voff[b + 1] += voff[b]
    gvid = np.empty(voff[nbricks], np.int32)
    loc = np.empty(nv, np.int32)
    tri = np.empty((nf, 3), np.int32)
    for i in range(nv):
        seen[i] = -1
    for b in range(nbricks):
        m = 0
        for r in range(foff[b], foff[b + 1]):
            for k in range(3):
                w = f[fperm[r], k]
                if seen[w] != b:
                    seen[w] = b
                    loc[w] = m
                    gvid[voff[b] + m] = w
                    m += 1
                tri[r, k] = loc[w]
    return foff, fperm, tri, voff, gvid, shared


def _brick(b, bv, bvraw, btri, block, bQ, bvn, voff, foff, targets, par, guards, tdead, parent, counts) -> None:
    """:func:`_collapse` on brick b's own slices (so the bricks can run on threads in any
    order: the result does not depend on the number of threads), its results into tdead
    (F,), parent (sum V_b,) local ids, counts (B, 8): live, collapses, sweeps, rejections.
    Python, not a compiled kernel: the collapse (nogil) runs compiled, and no second
    kernel links (and optimises again) its code."""
    v0, v1, f0, f1 = int(voff[b]), int(voff[b + 1]), int(foff[b]), int(foff[b + 1])
    if f1 == f0:
        return
    td, live, col, sw, rej, par_b = _collapse(bv[v0:v1], bvraw[v0:v1], btri[f0:f1], block[v0:v1], bQ[v0:v1],
                                              bvn[v0:v1], par[0], par[1], int(targets[b]), *guards)
    tdead[f0:f1] = td
    parent[v0:v1] = par_b
    counts[b, :3] = (live, col, sw)
    counts[b, 3:] = rej


#: meshes of more than BRICK_FACES faces are cut into slabs of about that many faces (at
#: most MAX_BRICKS) along their longest axis, simplified in parallel with the faces that
#: touch another slab left as they are, then the seams in one more pass
BRICK_FACES = 250_000
MAX_BRICKS = 16


def bricks_for(faces: int) -> int:
    """Number of slabs for a mesh of this many faces (a function of the size alone, never of
    the thread count, so the result is the same on any machine)."""
    return int(max(1, min(MAX_BRICKS, faces // BRICK_FACES)))


def simplify_qem(v: np.ndarray, f: np.ndarray, settings: SimplifySettings = SimplifySettings(), *,
                 locked: np.ndarray | None = None, bricks: int | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Collapse edges of the mesh (v (V, 3) float64, f (F, 3) int) by quadric cost, see the
    module docstring. locked (V,) bool: vertices that keep their position and all their
    edges (vertices on boundary edges are locked too). The input must be a valid mesh
    (every edge used by one or two faces, consistently wound; see repair.check_mesh).
    bricks: number of slabs simplified in parallel first (default :func:`bricks_for`).

    Returns (vertices (V', 3) float64, faces (F', 3) int32, info): the surviving vertices
    in their input order, the live faces in their input order within each slab; info:
    faces, collapses, sweeps, bricks, locked (count), rejected_* (collapses refused by each
    test, counted per try), vertex_map ((V,) int32: the output vertex each input vertex
    was collapsed into), source ((V',) int64: the input vertex each output vertex is; a
    locked vertex keeps its input position exactly, so a piece's seam can be matched
    vertex for vertex with its neighbour's)."""
    v = np.ascontiguousarray(v, np.float64)
    f = np.ascontiguousarray(f, np.int32)
    nv, nf = v.shape[0], f.shape[0]
    lock = np.zeros(nv, np.uint8) if locked is None else np.asarray(locked, bool).astype(np.uint8)
    if nf == 0:
        return v.copy(), f.copy(), {"faces": 0, "collapses": 0, "sweeps": 0, "bricks": 0, "locked": int(lock.sum()),
                                    "vertex_map": np.arange(nv, dtype=np.int32), "source": np.arange(nv)}
    s = settings
    Q = np.zeros((nv, 10))
    vn = np.zeros((nv, 3))
    _setup_nb(v, f, Q, vn)
    mean_e2 = 0.0
    if not s.max_cost < np.inf:   # the face-target schedule is in squared edge lengths
        e = v[f[:, 1]] - v[f[:, 0]]
        mean_e2 = float((e * e).sum(axis=1).mean())
        del e
    par = (float(s.max_cost), float(s.max_dist) ** 2)
    guards = (float(s.min_cos), float(s.min_quality), float(s.min_cos0), int(s.sweeps), float(s.first), int(s.extra),
              mean_e2)
    nb_ = bricks_for(nf) if bricks is None else max(1, int(bricks))
    counts = np.zeros((2, 8), np.int64)
    tri = f
    parent = np.arange(nv, dtype=np.int32)
    if nb_ > 1:
        ax = int(np.argmax(extent(v)))
        c = v[f[:, 0], ax] + v[f[:, 1], ax] + v[f[:, 2], ax]
        cuts = np.quantile(c, np.arange(1, nb_) / nb_)
        bid = np.searchsorted(cuts, c, side="right").astype(np.int64)
        del c
        foff, fperm, btri, voff, gvid, shared = _brick_layout(f, bid, nb_, nv)
        del bid
        # the slabs' own copies, from which the seam pass's are taken (not beside them)
        bQ = Q[gvid]
        bvn = vn[gvid]
        del Q, vn
        bv = v[gvid]
        block = lock[gvid] | shared[gvid]
        targets = np.zeros(nb_, np.int64)
        if s.target_faces > 0:
            targets[:] = np.maximum(1, (s.target_faces * np.diff(foff)) // nf)
        tdead = np.zeros(nf, np.uint8)
        bpar = np.empty(gvid.shape[0], np.int32)
        bc = np.zeros((nb_, 8), np.int64)
        from ..fractal.packets import _run
        _run(_brick, nb_, bv, v[gvid], btri, block, bQ, bvn, voff, foff, targets, par, guards, tdead, bpar, bc)
        del block
        counts[0] = bc.sum(axis=0)
        counts[0, 2] = bc[:, 2].max()
        # parents back to global ids (a local parent lies in the same brick)
        bpar = gvid[bpar + np.repeat(voff[:-1], np.diff(voff)).astype(np.int32)]
        parent[gvid] = bpar
        del bpar
        keep = tdead == 0
        tri = gvid[btri[keep] + np.repeat(voff[:-1], np.diff(foff))[keep, None].astype(np.int32)]
        del btri, fperm, tdead, keep
        row = np.empty(nv, np.int64)   # a vertex's row in the slabs' copies (a shared one's last: the same values)
        row[gvid] = np.arange(gvid.shape[0])
        del gvid
    else:
        bQ, bvn, bv, row = Q, vn, v, None
        del Q, vn
        tri = f
    # the seam pass on the vertices the live faces use, renumbered in their order (ids keep
    # their order, so the collapse's choices are the same), not on every input vertex
    src = np.flatnonzero(np.bincount(tri.ravel(), minlength=nv))
    if row is None and src.shape[0] == nv:   # one slab, every vertex used: nothing to renumber
        vp, Q, vn, vraw, slock = v.copy(), bQ, bvn, v, lock
        tri = tri.copy()
    else:
        at = src if row is None else row[src]
        vp = bv[at]
        Q = bQ[at]
        bQ = None   # (not two whole sets of quadrics at once)
        vn = bvn[at]
        del at
        loc = np.zeros(nv, np.int32)
        loc[src] = np.arange(src.shape[0], dtype=np.int32)
        tri = loc[tri]
        del loc
        vraw, slock = v[src], lock[src]
    del bv, bQ, bvn, row
    tdead, live, col, sw, rej, par2 = _collapse(vp, vraw, tri, slock, Q, vn, *par, int(s.target_faces), guards[0],
                                                guards[1], guards[2], guards[3], guards[4], guards[5], mean_e2)
    del vraw
    del Q, vn
    lock[src] = slock   # (the pass locks the vertices on boundary edges)
    counts[1, :3] = (live, col, sw)
    counts[1, 3:] = rej
    to = np.arange(nv, dtype=np.int32)
    to[src] = src[par2]
    parent = to[parent]
    del to
    tri = tri[tdead == 0]
    sused = np.zeros(src.shape[0], bool)
    sused[tri.ravel()] = True
    used = np.zeros(nv, bool)
    used[src[sused]] = True
    remap = (np.cumsum(used) - 1).astype(np.int32)
    tri = remap[src[tri]]
    vp = vp[sused]
    tot = counts.sum(axis=0)
    return vp, tri, {"faces": int(live), "collapses": int(tot[1]), "sweeps": int(counts[0, 2] + sw),
                                  "bricks": nb_, "locked": int(lock.sum()), "vertex_map": remap[parent],
                                  "source": np.flatnonzero(used),
                                  "rejected_link": int(tot[3]), "rejected_degenerate": int(tot[4]),
                                  "rejected_normal": int(tot[5]), "rejected_quality": int(tot[6]),
                                  "rejected_distance": int(tot[7])}
