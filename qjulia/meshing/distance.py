"""Exact point-to-surface distances through a uniform grid of triangles (numba).

The meshes measured here come from a grid (marching cubes, then simplification), so their
triangles are small against the bounding box: a uniform grid whose cells hold every
triangle whose bounding box overlaps them answers a nearest-triangle query by looking at
a few cells. The query is exact: the search stops only when no unvisited cell can hold a
triangle nearer than the best one found (any triangle within distance r of p has its
bounding box, hence one of its cells, inside the box p +- r).

The same meshes' chords (the wall-thickness report, qjulia.meshing.printprep) are rays cast
through a dense uniform grid of their triangles (:class:`ChordGrid`): a 3D-DDA walk
(Amanatides and Woo) over the cells the ray crosses, a plane test and Moller-Trumbore in
float64 on the triangles of each, stopped at the first cell whose far side lies beyond the
nearest hit, or beyond the longest chord asked for (a chord capped at T costs what its first
T does). Its numpy twin is :func:`ray_exits_np` (every ray against every triangle).

The simplifier's error check needs the exact distance only where it is large: for each raw
vertex of a collapse, the faces around the vertex it was collapsed into give an upper bound
in a few triangle tests (:func:`candidate_distances`), and only the bounds over a threshold
are made exact (:func:`exact_within`: one pass over the triangles against those few
points, each triangle's box grown by the largest bound) in :func:`collapse_distances`.

Distances are Euclidean, in the units of the vertices, float64. Kernels: the closest point
on a triangle (Ericson, "Real-Time Collision Detection", 5.1.5), its numpy twin
:func:`point_triangle_np`, and :func:`distance_to_surface_np` (brute force over all
triangles), which the tests hold equal to :func:`distance_to_surface`. Queries run in
on threads over shares of the points (nogil kernels, :func:`qjulia.fractal.packets._run`);
each point's result depends on nothing else, so any thread count gives the same numbers.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .arrays import bounds, row_norms

__all__ = ["TriangleGrid", "distance_to_surface", "distance_to_surface_np", "point_triangle_np", "surface_samples",
           "ChordGrid", "ray_exits_np", "vertex_frames", "bin_triangles_np", "slab_cuts",
           "sample_sources", "distances", "csr", "candidate_distances", "candidate_distances_np",
           "exact_within", "collapse_distances"]

#: cells per axis at most (cell keys packed with the triangle index into one int64)
MAX_CELLS = 1024


#: default cell edge, in mean triangle-edge lengths
CELL_EDGES = 2.0


@nb.njit(cache=True, error_model="numpy")
def _seg_d2(px, py, pz, ax, ay, az, bx, by, bz):  # pragma: no cover - compiled
    """Squared distance from p to the segment ab (a point when a == b)."""
    ux = bx - ax
    uy = by - ay
    uz = bz - az
    uu = ux * ux + uy * uy + uz * uz
    t = 0.0
    if uu > 0.0:
        t = ((px - ax) * ux + (py - ay) * uy + (pz - az) * uz) / uu
        t = min(max(t, 0.0), 1.0)
    return (px - ax - t * ux) ** 2 + (py - ay - t * uy) ** 2 + (pz - az - t * uz) ** 2


@nb.njit(cache=True, error_model="numpy")
def _pt_tri_d2(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):  # pragma: no cover - compiled
    """Squared distance from p to the triangle abc (Ericson's Voronoi-region walk; a
    degenerate triangle, where no region holds p, by its three edges)."""
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    apx = px - ax
    apy = py - ay
    apz = pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx = ax
        qy = ay
        qz = az
    else:
        bpx = px - bx
        bpy = py - by
        bpz = pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        vc = d1 * d4 - d3 * d2
        cpx = px - cx
        cpy = py - cy
        cpz = pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx = bx
            qy = by
            qz = bz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            t = d1 / (d1 - d3) if d1 - d3 > 0.0 else 0.0
            qx = ax + t * abx
            qy = ay + t * aby
            qz = az + t * abz
        elif d6 >= 0.0 and d5 <= d6:
            qx = cx
            qy = cy
            qz = cz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            t = d2 / (d2 - d6) if d2 - d6 > 0.0 else 0.0
            qx = ax + t * acx
            qy = ay + t * acy
            qz = az + t * acz
        elif va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
            den = (d4 - d3) + (d5 - d6)
            t = (d4 - d3) / den if den > 0.0 else 0.0
            qx = bx + t * (cx - bx)
            qy = by + t * (cy - by)
            qz = bz + t * (cz - bz)
        else:
            s = va + vb + vc
            if s > 0.0:
                v = vb / s
                w = vc / s
                qx = ax + abx * v + acx * w
                qy = ay + aby * v + acy * w
                qz = az + abz * v + acz * w
            else:   # degenerate (zero area): the nearest of its three edges
                return min(_seg_d2(px, py, pz, ax, ay, az, bx, by, bz),
                           min(_seg_d2(px, py, pz, bx, by, bz, cx, cy, cz),
                               _seg_d2(px, py, pz, cx, cy, cz, ax, ay, az)))
    return (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2


def point_triangle_np(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """numpy twin of the point-triangle kernel: distances (N,) from points p (N, 3) to the
    triangles (a, b, c) (N, 3 each), by the same Voronoi regions, tested in the same order."""
    p, a, b, c = (np.asarray(x, np.float64) for x in (p, a, b, c))
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    dot = lambda x, y: (x * y).sum(axis=1)  # noqa: E731
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    def ratio(num, den):   # 0 where the denominator is not positive (a zero-length edge)
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    t_ab = ratio(d1, d1 - d3)
    t_ac = ratio(d2, d2 - d6)
    t_bc = ratio(d4 - d3, (d4 - d3) + (d5 - d6))
    s = va + vb + vc
    v, w = ratio(vb, s), ratio(vc, s)
    regions = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
        s > 0,
    ]
    choices = [a, b, a + t_ab[:, None] * ab, c, a + t_ac[:, None] * ac, b + t_bc[:, None] * (c - b),
               a + ab * v[:, None] + ac * w[:, None]]
    q = np.select([r[:, None] for r in regions], choices, np.nan)
    d2 = ((p - q) ** 2).sum(axis=1)

    def seg(x, y):   # degenerate triangles: the nearest of the three edges
        u = y - x
        uu = (u * u).sum(axis=1)
        t = np.clip(ratio(((p - x) * u).sum(axis=1), uu), 0.0, 1.0)
        return (((p - x) - t[:, None] * u) ** 2).sum(axis=1)
    deg = ~np.any(regions, axis=0)
    if deg.any():
        d2[deg] = np.minimum(seg(a, b), np.minimum(seg(b, c), seg(c, a)))[deg]
    return np.sqrt(d2)


# ----------------------------------------------------------------------------
# the grid

@nb.njit(cache=True, error_model="numpy")
def _tri_cells(v, f, lo, h, n, out_range):  # pragma: no cover - compiled
    """Per triangle its cell range (i0 j0 k0 i1 j1 k1) into out_range (F, 6); returns the
    number of (triangle, cell) pairs."""
    total = 0
    for t in range(f.shape[0]):
        for ax in range(3):
            a = v[f[t, 0], ax]
            b = v[f[t, 1], ax]
            c = v[f[t, 2], ax]
            mn = min(a, min(b, c))
            mx = max(a, max(b, c))
            i0 = int(math.floor((mn - lo[ax]) / h))
            i1 = int(math.floor((mx - lo[ax]) / h))
            out_range[t, ax] = min(max(i0, 0), n[ax] - 1)
            out_range[t, 3 + ax] = min(max(i1, 0), n[ax] - 1)
        total += ((out_range[t, 3] - out_range[t, 0] + 1) * (out_range[t, 4] - out_range[t, 1] + 1)
                  * (out_range[t, 5] - out_range[t, 2] + 1))
    return total


@nb.njit(cache=True, error_model="numpy")
def _fill_pairs(rng, n, pairs):  # pragma: no cover - compiled
    k = 0
    for t in range(rng.shape[0]):
        for i in range(rng[t, 0], rng[t, 3] + 1):
            for j in range(rng[t, 1], rng[t, 4] + 1):
                for l in range(rng[t, 2], rng[t, 5] + 1):
                    key = (np.int64(i) * n[1] + j) * n[2] + l
                    pairs[k] = (key << 32) | t
                    k += 1


@nb.njit(cache=True, error_model="numpy")
def _hash_cells(pairs, mask):  # pragma: no cover - compiled
    """From the sorted pairs: items (P,) int32 triangle ids, and an open-addressing table
    (keys (S,) int64, -1 empty; start, stop (S,) int64) of the occupied cells."""
    size = mask + 1
    keys = np.empty(size, np.int64)   # loops, not np.full (one more compiled function)
    for s in range(size):
        keys[s] = -1
    start = np.zeros(size, np.int64)
    stop = np.zeros(size, np.int64)
    items = np.empty(pairs.shape[0], np.int32)
    i = 0
    npairs = pairs.shape[0]
    while i < npairs:
        key = pairs[i] >> 32
        j = i
        while j < npairs and (pairs[j] >> 32) == key:
            items[j] = np.int32(pairs[j] & 0xFFFFFFFF)
            j += 1
        s = (key * 0x9E3779B97F4A7C15) & mask
        while keys[s] != -1:
            s = (s + 1) & mask
        keys[s] = key
        start[s] = i
        stop[s] = j
        i = j
    return items, keys, start, stop


@nb.njit(cache=True, error_model="numpy")
def _cell_order(pairs, nf, nv, f):  # pragma: no cover - compiled
    """Renumber triangles in the order the sorted pairs first name them (by their lowest
    cell) and vertices by first use in that order; rewrites the pairs' triangle ids.
    Returns (perm (F,) old triangle per new id, vperm (V',) old vertex per new id, f_new)."""
    newt = np.empty(nf, np.int64)   # loops, not np.full (one more compiled function)
    for t in range(nf):
        newt[t] = -1
    perm = np.empty(nf, np.int64)
    k = 0
    for r in range(pairs.shape[0]):
        t = pairs[r] & 0xFFFFFFFF
        if newt[t] < 0:
            newt[t] = k
            perm[k] = t
            k += 1
        pairs[r] = (pairs[r] & ~np.int64(0xFFFFFFFF)) | newt[t]
    newv = np.empty(nv, np.int64)
    for w in range(nv):
        newv[w] = -1
    vperm = np.empty(nv, np.int64)
    fn = np.empty((nf, 3), np.int32)
    m = 0
    for i in range(nf):
        for j in range(3):
            w = f[perm[i], j]
            if newv[w] < 0:
                newv[w] = m
                vperm[m] = w
                m += 1
            fn[i, j] = newv[w]
    return perm, vperm[:m], fn


@nb.njit(cache=True, error_model="numpy", inline="always")
def _lookup(keys, mask, key):  # pragma: no cover - compiled
    s = (key * 0x9E3779B97F4A7C15) & mask
    while True:
        k = keys[s]
        if k == key:
            return s
        if k == -1:
            return -1
        s = (s + 1) & mask


@nb.njit(cache=True, error_model="numpy")
def _spheres(v, f, out):  # pragma: no cover - compiled
    """Per triangle a bounding sphere (centre x y z, radius) in float32, rounded so that it
    still holds the triangle."""
    for t in range(f.shape[0]):
        a = f[t, 0]
        b = f[t, 1]
        c = f[t, 2]
        cx = (v[a, 0] + v[b, 0] + v[c, 0]) / 3.0
        cy = (v[a, 1] + v[b, 1] + v[c, 1]) / 3.0
        cz = (v[a, 2] + v[b, 2] + v[c, 2]) / 3.0
        r2 = 0.0
        for k in range(3):
            w = f[t, k]
            r2 = max(r2, (v[w, 0] - cx) ** 2 + (v[w, 1] - cy) ** 2 + (v[w, 2] - cz) ** 2)
        out[t, 0] = cx
        out[t, 1] = cy
        out[t, 2] = cz
        sx = np.float64(out[t, 0]) - cx
        sy = np.float64(out[t, 1]) - cy
        sz = np.float64(out[t, 2]) - cz
        out[t, 3] = (math.sqrt(r2) + math.sqrt(sx * sx + sy * sy + sz * sz)) * (1.0 + 1e-6) + 1e-30
        while np.float64(out[t, 3]) < math.sqrt(r2) + math.sqrt(sx * sx + sy * sy + sz * sz):
            out[t, 3] = np.float64(out[t, 3]) * (1.0 + 1e-6)


@nb.njit(cache=True, error_model="numpy")
def _cell_best(v, f, sph, items, keys, start, stop, mask, n, i, j, l, px, py, pz, best):  # pragma: no cover
    """best (squared distance so far) lowered by the triangles of cell (i, j, l): first the
    triangle whose bounding sphere comes nearest, then the others whose sphere can still
    beat the best."""
    s = _lookup(keys, mask, (np.int64(i) * n[1] + j) * n[2] + l)
    if s < 0:
        return best
    lo = start[s]
    hi = stop[s]
    near = -1
    dn = np.inf
    for r in range(lo, hi):
        t = items[r]
        dx = px - sph[t, 0]
        dy = py - sph[t, 1]
        dz = pz - sph[t, 2]
        dd = math.sqrt(dx * dx + dy * dy + dz * dz) - sph[t, 3]
        if dd < dn:
            dn = dd
            near = r
    rb = math.sqrt(best)
    if dn >= rb:
        return best
    for k in range(hi - lo + 1):
        r = near if k == 0 else lo + k - 1
        if k > 0 and r == near:
            continue
        t = items[r]
        dx = px - sph[t, 0]
        dy = py - sph[t, 1]
        dz = pz - sph[t, 2]
        lim = rb + sph[t, 3]
        if dx * dx + dy * dy + dz * dz > lim * lim:   # the whole triangle is farther than the best
            continue
        a = f[t, 0]
        b = f[t, 1]
        c = f[t, 2]
        d2 = _pt_tri_d2(px, py, pz, v[a, 0], v[a, 1], v[a, 2], v[b, 0], v[b, 1], v[b, 2], v[c, 0], v[c, 1], v[c, 2])
        if d2 < best:
            best = d2
            rb = math.sqrt(best)
    return best


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _query(tk, ntasks, pts, v, f, sph, items, keys, start, stop, mask, lo, h, n, out):  # pragma: no cover - compiled
    """Task tk of ntasks (a contiguous share of the points): the exact distance of each
    point to the grid's triangles into out."""
    nmax = max(n[0], max(n[1], n[2]))
    m = pts.shape[0]
    for q in range(m * tk // ntasks, m * (tk + 1) // ntasks):
        px = pts[q, 0]
        py = pts[q, 1]
        pz = pts[q, 2]
        ci = min(max(int(math.floor((px - lo[0]) / h)), 0), n[0] - 1)
        cj = min(max(int(math.floor((py - lo[1]) / h)), 0), n[1] - 1)
        ck = min(max(int(math.floor((pz - lo[2]) / h)), 0), n[2] - 1)
        best = np.inf
        k = 0
        while k <= nmax:   # Chebyshev shells around the point's cell until a triangle is found
            for i in range(max(ci - k, 0), min(ci + k, n[0] - 1) + 1):
                for j in range(max(cj - k, 0), min(cj + k, n[1] - 1) + 1):
                    for l in range(max(ck - k, 0), min(ck + k, n[2] - 1) + 1):
                        if max(abs(i - ci), max(abs(j - cj), abs(l - ck))) != k:
                            continue
                        best = _cell_best(v, f, sph, items, keys, start, stop, mask, n, i, j, l, px, py, pz, best)
            if best < np.inf:
                break
            k += 1
        r = math.sqrt(best)
        # every cell the box p +- r overlaps, outside the shells already searched
        i0 = min(max(int(math.floor((px - r - lo[0]) / h)), 0), n[0] - 1)
        i1 = min(max(int(math.floor((px + r - lo[0]) / h)), 0), n[0] - 1)
        j0 = min(max(int(math.floor((py - r - lo[1]) / h)), 0), n[1] - 1)
        j1 = min(max(int(math.floor((py + r - lo[1]) / h)), 0), n[1] - 1)
        l0 = min(max(int(math.floor((pz - r - lo[2]) / h)), 0), n[2] - 1)
        l1 = min(max(int(math.floor((pz + r - lo[2]) / h)), 0), n[2] - 1)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for l in range(l0, l1 + 1):
                    if max(abs(i - ci), max(abs(j - cj), abs(l - ck))) <= k:
                        continue
                    best = _cell_best(v, f, sph, items, keys, start, stop, mask, n, i, j, l, px, py, pz, best)
        out[q] = math.sqrt(best)


def _tasks(m: int) -> int:
    """Tasks for m queries: about 4096 each, at most 64 (a function of m alone)."""
    return int(max(1, min(64, m // 4096)))


class TriangleGrid:
    """Triangles (v (V, 3), f (F, 3)) binned into a uniform grid of cells of edge h (default:
    CELL_EDGES mean edge lengths, at most MAX_CELLS cells per axis) over their bounding box;
    :meth:`distances` answers exact nearest-surface queries."""

    def __init__(self, v: np.ndarray, f: np.ndarray, *, cell: float | None = None):
        self.v = np.ascontiguousarray(v, np.float64)
        self.f = np.ascontiguousarray(f, np.int32)
        if self.f.shape[0] == 0:
            raise ValueError("TriangleGrid: no triangles")
        lo, hi = self.v.min(axis=0), self.v.max(axis=0)
        ext = float((hi - lo).max())
        if cell is None:
            e = self.v[self.f[:, 1]] - self.v[self.f[:, 0]]
            cell = CELL_EDGES * float(np.sqrt((e * e).sum(axis=1)).mean())
            del e
        h = max(float(cell), ext / MAX_CELLS * (1 + 1e-9), 1e-300)
        self.lo, self.h = lo.astype(np.float64), h
        self.n = np.minimum(np.floor((hi - lo) / h).astype(np.int64) + 1, MAX_CELLS)
        rng = np.empty((self.f.shape[0], 6), np.int64)
        total = _tri_cells(self.v, self.f, self.lo, h, self.n, rng)
        pairs = np.empty(total, np.int64)
        _fill_pairs(rng, self.n, pairs)
        del rng
        pairs.sort()
        # triangles and vertices renumbered so that a cell's triangles sit together in memory
        _, vperm, self.f = _cell_order(pairs, self.f.shape[0], self.v.shape[0], self.f)
        self.v = self.v[vperm]
        del vperm
        self.mask, self.items, self.keys, self.start, self.stop, ncell = _cell_table(pairs)
        self.sph = np.empty((self.f.shape[0], 4), np.float32)
        _spheres(self.v, self.f, self.sph)
        self.pairs = int(total)
        self.cells = ncell

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Exact distance (P,) float64 from each point (P, 3) to the nearest triangle."""
        pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
        out = np.empty(pts.shape[0])
        if pts.shape[0]:
            from ..fractal.packets import _run
            nt = _tasks(pts.shape[0])
            _run(_query, nt, nt, pts, self.v, self.f, self.sph, self.items, self.keys, self.start, self.stop, self.mask,
                 self.lo, self.h, self.n, out)
        return out


def distance_to_surface(points: np.ndarray, v: np.ndarray, f: np.ndarray, *, cell: float | None = None) -> np.ndarray:
    """Exact distance (P,) float64 from each point (P, 3) to the triangle surface (v, f)."""
    return TriangleGrid(v, f, cell=cell).distances(points)


def distance_to_surface_np(points: np.ndarray, v: np.ndarray, f: np.ndarray, *, chunk: int = 256) -> np.ndarray:
    """numpy twin of :func:`distance_to_surface`: every point against every triangle (for
    small meshes only: P x F work)."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    v = np.asarray(v, np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    out = np.empty(pts.shape[0])
    for s in range(0, pts.shape[0], chunk):
        p = pts[s:s + chunk]
        m = p.shape[0]
        d = point_triangle_np(np.repeat(p, len(f), axis=0), np.tile(a, (m, 1)), np.tile(b, (m, 1)),
                              np.tile(c, (m, 1)))
        out[s:s + m] = d.reshape(m, len(f)).min(axis=1)
    return out


def _half_edges(f: np.ndarray) -> np.ndarray:
    """(E, 2) int: the directed edges s -> d of f with s < d, in face-corner order: in a
    closed, consistently wound mesh every edge once."""
    s = np.asarray(f).reshape(-1)
    d = np.roll(np.asarray(f), -1, axis=1).reshape(-1)
    k = s < d
    return np.stack([s[k], d[k]], axis=1)


def surface_samples(v: np.ndarray, f: np.ndarray, *, closed: bool = False) -> np.ndarray:
    """Deterministic samples of a triangle surface: every vertex, every face's centroid and
    the midpoints of its three edges ((V + 4F, 3) float64); closed: each edge's midpoint
    once (V + F + E samples; for closed meshes, where every edge has two faces)."""
    v = np.asarray(v, np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    if closed:
        e = _half_edges(f)
        return np.concatenate([v, (a + b + c) / 3.0, 0.5 * (v[e[:, 0]] + v[e[:, 1]])])
    return np.concatenate([v, (a + b + c) / 3.0, 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)])


def sample_sources(nv: int, f: np.ndarray, idx: np.ndarray, *, closed: bool = False) -> np.ndarray:
    """The mesh vertices each sample idx (K,) of :func:`surface_samples` comes from: (K, 3)
    int (a vertex three times, a face's corners, an edge's ends and its first end again)."""
    idx = np.asarray(idx, np.int64)
    f = np.asarray(f)
    nf = f.shape[0]
    out = np.empty((idx.size, 3), np.int64)
    vert = idx < nv
    out[vert] = idx[vert, None]
    face = (idx >= nv) & (idx < nv + nf)
    out[face] = f[idx[face] - nv]
    mid = idx >= nv + nf
    if mid.any():
        k = idx[mid] - nv - nf
        if closed:
            e = _half_edges(f)[k]
        else:
            t, j = k % nf, k // nf      # blocks a+b, b+c, c+a of every face
            e = np.stack([f[t, j], f[t, (j + 1) % 3]], axis=1)
        out[mid] = np.concatenate([e, e[:, :1]], axis=1)
    return out


def distances(v_a, f_a, v_b, f_b, *, grid_a: TriangleGrid | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact distances both ways, in the units of the vertices: (d_ab (V_a,): each vertex of
    A to the surface of B, pts (S, 3): :func:`surface_samples` of B, d_ba (S,): each of them
    to the surface of A). grid_a: A's grid when already built (A is the raw mesh, measured
    against more than once)."""
    d_ab = distance_to_surface(v_a, v_b, f_b)
    pts = surface_samples(v_b, np.asarray(f_b))
    ga = grid_a if grid_a is not None else TriangleGrid(v_a, f_a)
    return d_ab, pts, ga.distances(pts)


# ----------------------------------------------------------------------------
# bounds from candidate triangles, made exact where they matter (the simplifier's error)

#: tasks of the candidate and scan kernels (a fixed count, so any thread count gives the same numbers)
BOUND_TASKS = 16


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _candidates(tk, ntasks, pts, groups, start, items, v, f, out_d, out_t):  # pragma: no cover - compiled
    """Task tk of ntasks (a contiguous share of the points): the distance from pts[q] to the
    nearest of the triangles items[start[g]:start[g + 1]] of the groups g = groups[q, :]
    (-1: none; a group met again in the same row is skipped) into out_d[q] (inf: no
    candidate) and that triangle into out_t[q] (-1: none)."""
    m = pts.shape[0]
    for q in range(m * tk // ntasks, m * (tk + 1) // ntasks):
        px = pts[q, 0]
        py = pts[q, 1]
        pz = pts[q, 2]
        best = np.inf
        bt = -1
        for k in range(groups.shape[1]):
            g = groups[q, k]
            seen = g < 0
            for kk in range(k):
                seen = seen or groups[q, kk] == g
            if seen:
                continue
            for r in range(start[g], start[g + 1]):
                t = items[r]
                a = f[t, 0]
                b = f[t, 1]
                c = f[t, 2]
                d2 = _pt_tri_d2(px, py, pz, v[a, 0], v[a, 1], v[a, 2], v[b, 0], v[b, 1], v[b, 2], v[c, 0], v[c, 1],
                                v[c, 2])
                if d2 < best:
                    best = d2
                    bt = t
        out_d[q] = math.sqrt(best)
        out_t[q] = bt


def csr(keys: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(start (n + 1,) int64, items (len(keys),) int32): items[start[g]:start[g + 1]] are the
    positions i with keys[i] == g, ascending (keys int, 0 <= keys < n)."""
    keys = np.asarray(keys).ravel()
    start = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(keys, minlength=n), out=start[1:])
    return start, np.argsort(keys, kind="stable").astype(np.int32)


def candidate_distances(points: np.ndarray, groups: np.ndarray, start: np.ndarray, items: np.ndarray,
                        v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Upper bounds of the distance from each point (P, 3) to the surface (v, f): the
    distance (P,) float64 to the nearest of its candidate triangles, the triangles
    items[start[g]:start[g + 1]] of its groups g = groups[p, :] ((P, k) int, -1: none), and
    that triangle (P,) int64 (-1 and inf where a point has no candidate). Exact wherever
    the nearest triangle is a candidate; never below the exact distance. Numpy twin:
    :func:`candidate_distances_np`."""
    from ..fractal.packets import _run
    pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    g = np.ascontiguousarray(groups, np.int64).reshape(pts.shape[0], -1)
    out_d = np.empty(pts.shape[0])
    out_t = np.empty(pts.shape[0], np.int64)
    if pts.shape[0]:
        _run(_candidates, BOUND_TASKS, BOUND_TASKS, pts, g, np.ascontiguousarray(start, np.int64),
             np.ascontiguousarray(items, np.int32), np.ascontiguousarray(v, np.float64),
             np.ascontiguousarray(f, np.int32), out_d, out_t)
    return out_d, out_t


def candidate_distances_np(points, groups, start, items, v, f) -> tuple[np.ndarray, np.ndarray]:
    """numpy twin of :func:`candidate_distances` (the same candidates, a repeated group once;
    the triangle: the first of the nearest in the kernel's visiting order)."""
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    g = np.asarray(groups, np.int64).reshape(pts.shape[0], -1)
    start, items = np.asarray(start, np.int64), np.asarray(items, np.int64)
    dup = np.zeros(g.shape, bool)
    for k in range(1, g.shape[1]):
        dup[:, k] = (g[:, :k] == g[:, k:k + 1]).any(axis=1)
    q, k = np.nonzero((g >= 0) & ~dup)                       # row-major: the kernel's order
    gg = g[q, k]
    cnt = start[gg + 1] - start[gg]
    qq = np.repeat(q, cnt)
    off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    t = items[np.repeat(start[gg], cnt) + off]
    v = np.asarray(v, np.float64)
    f = np.asarray(f)
    d = point_triangle_np(pts[qq], v[f[t, 0]], v[f[t, 1]], v[f[t, 2]])
    out_d = np.full(pts.shape[0], np.inf)
    np.minimum.at(out_d, qq, d)
    out_t = np.full(pts.shape[0], -1, np.int64)
    first = np.flatnonzero(d == out_d[qq])
    qf, keep = np.unique(qq[first], return_index=True)       # the first nearest of each point
    out_t[qf] = t[first[keep]]
    return out_d, out_t


@nb.njit(cache=True, error_model="numpy")
def _grown_range(ca, cb, cc, reach, plo, h, pn):  # pragma: no cover - compiled
    """The cells (i0, i1) along one axis that a triangle whose corners have the coordinates
    ca, cb, cc on it overlaps with its box grown by reach, clipped to [0, pn) (plo: the
    grid's low end on the axis); i1 < i0 when none. Scalars only, none of them a constant
    at the call (numba compiles a callee once per literal argument)."""
    mn = min(ca, min(cb, cc)) - reach
    mx = max(ca, max(cb, cc)) + reach
    i0 = max(int(math.floor((mn - plo) / h)), 0)
    i1 = min(int(math.floor((mx - plo) / h)), pn - 1)
    return i0, i1


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _scan(tk, ntasks, v, f, reach, plo, c, pn, pkeys, pmask, pstart, pstop, pitems, pts, best):  # pragma: no cover
    """Task tk of ntasks (a contiguous share of the triangles): best[tk, p] (squared, set
    to the bound before) lowered to the squared distance from pts[p] to each triangle whose
    box grown by reach holds the point (the points hashed by cells of edge c from plo, pn
    cells per axis: pkeys, pmask, pstart, pstop, pitems as :func:`_hash_cells`)."""
    nf = f.shape[0]
    for t in range(nf * tk // ntasks, nf * (tk + 1) // ntasks):
        a = f[t, 0]
        b = f[t, 1]
        cc = f[t, 2]
        i0, i1 = _grown_range(v[a, 0], v[b, 0], v[cc, 0], reach, plo[0], c, pn[0])
        j0, j1 = _grown_range(v[a, 1], v[b, 1], v[cc, 1], reach, plo[1], c, pn[1])
        l0, l1 = _grown_range(v[a, 2], v[b, 2], v[cc, 2], reach, plo[2], c, pn[2])
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for l in range(l0, l1 + 1):
                    s = _lookup(pkeys, pmask, (np.int64(i) * pn[1] + j) * pn[2] + l)
                    if s < 0:
                        continue
                    for r in range(pstart[s], pstop[s]):
                        p = pitems[r]
                        d2 = _pt_tri_d2(pts[p, 0], pts[p, 1], pts[p, 2], v[a, 0], v[a, 1], v[a, 2], v[b, 0], v[b, 1],
                                        v[b, 2], v[cc, 0], v[cc, 1], v[cc, 2])
                        if d2 < best[tk, p]:
                            best[tk, p] = d2


def _cell_table(pairs: np.ndarray):
    """The open-addressing table of sorted pairs (cell << 32 | item, int64): (mask, items,
    keys, start, stop) as :func:`_hash_cells` gives them, in a table of the next power of two
    over twice the occupied cells (at least 16 slots), and the number of occupied cells."""
    ncell = int(np.count_nonzero(np.diff(pairs >> 32))) + 1
    mask = np.int64((1 << max(4, int(2 * ncell - 1).bit_length())) - 1)
    return (mask, *_hash_cells(pairs, mask), ncell)


def exact_within(points: np.ndarray, bound: np.ndarray, v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Exact distance (P,) float64 from each point (P, 3) to the surface (v, f), given a
    finite upper bound (P,) of each (:func:`candidate_distances`): one pass over the
    triangles, each tested against the points in the cells its bounding box grown by the
    largest bound overlaps (the nearest triangle of a point lies within its bound, so its
    grown box holds the point). Cost ~ triangles + the points near them; for the few points
    whose bound is not good enough. Numpy twin: :func:`distance_to_surface_np`."""
    pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    ub = np.asarray(bound, np.float64).reshape(-1)
    if pts.shape[0] == 0:
        return np.zeros(0)
    if not np.all(np.isfinite(ub)):
        raise ValueError("exact_within: every bound must be finite")
    v = np.ascontiguousarray(v, np.float64)
    f = np.ascontiguousarray(f, np.int32)
    # points in buckets of bounds within a factor 2 (at most 4 buckets): a loose bound does
    # not make every point's cells as wide as its own
    b = np.floor(np.log2(np.maximum(ub, 1e-300) / max(float(ub.min()), 1e-300))).clip(0, 3).astype(np.int64)
    if b.max() > 0:
        out = np.empty(pts.shape[0])
        for k in np.unique(b):
            sel = np.flatnonzero(b == k)
            out[sel] = _exact_within(pts[sel], ub[sel], v, f)
        return out
    return _exact_within(pts, ub, v, f)


def _exact_within(pts, ub, v, f):
    """:func:`exact_within` of one bucket (pts (P, 3), ub (P,) finite, v float64, f int32)."""
    from ..fractal.packets import _run
    reach = float(ub.max()) * (1.0 + 1e-9) + 1e-300
    plo = pts.min(axis=0)
    ext = float((pts.max(axis=0) - plo).max())
    fe = f[::max(1, f.shape[0] // 4096)]
    e = v[fe[:, 1]] - v[fe[:, 0]]
    c = max(reach, 2.0 * float(np.sqrt((e * e).sum(axis=1)).mean()), ext / (MAX_CELLS - 1), 1e-300)
    pn = np.minimum(np.floor((pts.max(axis=0) - plo) / c).astype(np.int64) + 1, MAX_CELLS)
    ci = np.minimum(np.floor((pts - plo) / c).astype(np.int64), pn - 1)
    pairs = (((ci[:, 0] * pn[1] + ci[:, 1]) * pn[2] + ci[:, 2]) << 32) | np.arange(pts.shape[0], dtype=np.int64)
    pairs.sort()
    mask, items, keys, start, stop, _ = _cell_table(pairs)
    ntasks = max(1, min(BOUND_TASKS, f.shape[0] // 4096, (1 << 23) // pts.shape[0]))   # best: at most 64 MB
    best = np.repeat((ub * ub)[None], ntasks, axis=0)
    _run(_scan, ntasks, ntasks, v, f, reach, plo, c, pn, keys, mask, start, stop, items, pts, best)
    return np.sqrt(np.minimum(best.min(axis=0), ub * ub))


def collapse_distances(v: np.ndarray, f: np.ndarray, vs: np.ndarray, fs: np.ndarray, vertex_map: np.ndarray,
                       exact_above: float) -> np.ndarray:
    """Distance (V,) float64 from each vertex of the raw mesh (v (V, 3), f (F, 3)) of a
    collapse to the simplified surface (vs (V', 3), fs (F', 3)): exact wherever it exceeds
    exact_above, a true upper bound no larger than exact_above elsewhere. vertex_map (V,):
    the simplified vertex each raw vertex was collapsed into (simplify_qem's vertex_map).

    The bound (:func:`candidate_distances`): the faces around the vertex it was collapsed
    into, then, where that is over exact_above, also the faces around the vertices its raw
    neighbours went to; every bound still over exact_above is replaced by the exact
    distance (:func:`exact_within`). So the maximum is exact whenever it exceeds
    exact_above, and each d > exact_above is decided exactly, at the cost of a few
    triangles per vertex instead of a grid search."""
    v = np.ascontiguousarray(v, np.float64)
    vs = np.ascontiguousarray(vs, np.float64)
    fs = np.ascontiguousarray(fs, np.int32)
    f = np.asarray(f)
    vmap = np.asarray(vertex_map, np.int64)
    st, it = csr(fs, vs.shape[0])
    it //= 3
    d, _ = candidate_distances(v, vmap[:, None], st, it, vs, fs)
    again = np.flatnonzero(d > exact_above)
    if again.size:
        mark = np.zeros(v.shape[0], bool)
        mark[again] = True
        ft = f[np.flatnonzero(mark[f].any(axis=1))]      # the raw faces around them
        owner = np.concatenate([ft[mark[ft[:, k]], k] for k in range(3)])
        grp = vmap[np.concatenate([ft[mark[ft[:, k]]] for k in range(3)])].ravel()
        owner = np.repeat(owner, 3)
        # each (vertex, group) once, and not the group the first pass scanned
        new = grp != vmap[owner]
        key = np.unique(owner[new] * vs.shape[0] + grp[new])
        if key.size:
            owner, grp = np.divmod(key, vs.shape[0])
            d2, _ = candidate_distances(v[owner], grp[:, None], st, it, vs, fs)
            np.minimum.at(d, owner, d2)
    _make_exact(d, v, exact_above, vs, fs)
    return d


def _make_exact(d: np.ndarray, pts: np.ndarray, above: float, v: np.ndarray, f: np.ndarray) -> int:
    """Replace the upper bounds d (P,) of the points pts (P, 3) over `above` by their exact
    distance to the surface (v, f), in place (an infinite bound: through a TriangleGrid);
    returns how many."""
    ref = np.flatnonzero(d > above)
    inf = ref[~np.isfinite(d[ref])]
    fin = ref[np.isfinite(d[ref])]
    if fin.size:
        d[fin] = exact_within(pts[fin], d[fin], v, f)
    if inf.size:
        d[inf] = TriangleGrid(v, f).distances(pts[inf])
    return int(ref.size)


# ----------------------------------------------------------------------------
# chords: rays cast through a dense uniform grid of triangles (the wall-thickness report)

#: default cell edge of a :class:`ChordGrid`, in mean triangle-edge lengths
CHORD_CELL_EDGES = 1.5
#: a triangle whose corners lie farther than this many cells from zero on its float32
#: plane (a sliver) gets no plane (is never passed over by the plane pre-test), and the
#: pre-test's widening (the planes' reach) is measured without it
PLANE_CAP = 1e-3
#: a ChordGrid's cell starts are int32 (half the memory of int64, and a faster walk) while its
#: (cell, triangle) pairs are at most this many, else int64
START32_PAIRS = (1 << 31) - 1
#: a ChordGrid has at most this many cells (the cell edge grows to keep under it; 2^24: 64 MiB of
#: int32 cell starts, the default cell edge of a 512 mesh, 3 % less survey CPU than 2^23 there)
MAX_CHORD_CELLS = 1 << 24
#: the default cell edge of a ChordGrid is measured on at most this many faces (every k-th)
EDGE_SAMPLE = 1 << 16
#: barycentric slack of the ray-triangle test: a ray through a shared edge hits both
#: triangles, never neither
BARY_SLACK = 1e-9


@nb.njit(cache=True, error_model="numpy")
def _cell_range(v, f, t, lo, h, n, rng):  # pragma: no cover - compiled
    """Triangle t's bounding-box cell range (i0 j0 k0 i1 j1 k1) into rng (6,)."""
    for ax in range(3):
        a = v[f[t, 0], ax]
        b = v[f[t, 1], ax]
        c = v[f[t, 2], ax]
        i0 = int(math.floor((min(a, min(b, c)) - lo[ax]) / h))
        i1 = int(math.floor((max(a, max(b, c)) - lo[ax]) / h))
        rng[ax] = min(max(i0, 0), n[ax] - 1)
        rng[3 + ax] = min(max(i1, 0), n[ax] - 1)


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _bin_slab(tk, slabs, v, f, lo, h, n, cut, start, items, fill):  # pragma: no cover - compiled
    """Task tk of slabs of the dense grid's cell lists (:meth:`ChordGrid.__init__`; twin
    :func:`bin_triangles_np`): the cells (i, j, k) of the slab cut[tk] <= i < cut[tk + 1]
    (cell index (i n1 + j) n2 + k: a range of indices no other slab has), each triangle in
    every cell its bounding box overlaps (start (C + 1,) int32, or int64 past START32_PAIRS
    pairs; items (P,) int32). fill False: each cell's count into start[c] (zeros before); fill True (start then holds each cell's end): the triangles walked backwards,
    each cell's end moved down to its start, so a cell lists its triangles in triangle order
    at items[start[c]:start[c + 1]], whatever the slabs."""
    i_lo = cut[tk]
    i_hi = cut[tk + 1] - 1
    rng = np.empty(6, np.int64)
    nf = f.shape[0]
    for q in range(nf):
        t = nf - 1 - q if fill else q
        if slabs > 1:   # another slab's triangle, by its first-axis range (as _cell_range takes it)
            a = v[f[t, 0], 0]
            b = v[f[t, 1], 0]
            c = v[f[t, 2], 0]
            if (min(max(int(math.floor((max(a, max(b, c)) - lo[0]) / h)), 0), n[0] - 1) < i_lo
                    or min(max(int(math.floor((min(a, min(b, c)) - lo[0]) / h)), 0), n[0] - 1) > i_hi):
                continue
        _cell_range(v, f, t, lo, h, n, rng)
        for i in range(max(rng[0], i_lo), min(rng[3], i_hi) + 1):
            for j in range(rng[1], rng[4] + 1):
                for k in range(rng[2], rng[5] + 1):
                    c = (i * n[1] + j) * n[2] + k
                    if fill:
                        start[c] -= 1
                        items[start[c]] = t
                    else:
                        start[c] += 1


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _grid_fill(tk, slabs, v, f, lo, h, n, cut, start, items, cap, planes, spheres, reach):  # pragma: no cover - compiled
    """The second pass of a ChordGrid's build, as slabs + 2 tasks: tasks 0 .. slabs - 1 fill
    the cell lists (:func:`_bin_slab`), task slabs the culling planes (:func:`_planes`, its
    reach into reach[0]), task slabs + 1 the bounding spheres (:func:`_spheres`)."""
    if tk < slabs:
        _bin_slab(tk, slabs, v, f, lo, h, n, cut, start, items, True)
    elif tk == slabs:
        reach[0] = _planes(v, f, lo, cap, planes)
    else:
        _spheres(v, f, spheres)


def slab_cuts(v: np.ndarray, f: np.ndarray, lo: np.ndarray, h: float, n: np.ndarray, slabs: int) -> np.ndarray:
    """(slabs + 1,) int64 cuts 0 = c0 <= c1 <= ... = n[0] of the grid's first axis into slabs
    of about equal numbers of triangles (by their first corners, every 16th face): only the
    balance of the build's tasks, never its result."""
    cut = np.empty(int(slabs) + 1, np.int64)
    cut[0], cut[-1] = 0, int(n[0])
    if slabs > 1:
        x = v[f[::16, 0], 0]
        i = np.clip(np.floor((x - lo[0]) / h).astype(np.int64), 0, int(n[0]) - 1)
        cum = np.cumsum(np.bincount(i, minlength=int(n[0])))
        cut[1:-1] = np.searchsorted(cum, cum[-1] * np.arange(1, slabs) / slabs, side="right")
        np.maximum.accumulate(cut, out=cut)
        np.minimum(cut, int(n[0]), out=cut)
    return cut


def bin_triangles_np(v: np.ndarray, f: np.ndarray, lo: np.ndarray, h: float, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """numpy twin of a ChordGrid's cell lists (:func:`_bin_slab`): (start (C + 1,) int64, items
    (P,) int32), the triangles of cell (i, j, k) (index (i n1 + j) n2 + k, C = n0 n1 n2) at
    items[start[c]:start[c + 1]], in triangle order, each triangle in every cell its bounding
    box overlaps (v (V, 3) float64, f (F, 3) int, cells of edge h from lo, n (3,) per axis)."""
    v = np.asarray(v, np.float64)
    tri = v[np.asarray(f)]                                                     # (F, 3 corners, 3)
    c0 = np.clip(np.floor((tri.min(axis=1) - lo) / h).astype(np.int64), 0, n - 1)
    c1 = np.clip(np.floor((tri.max(axis=1) - lo) / h).astype(np.int64), 0, n - 1)
    keys, tris = [], []
    for t in range(f.shape[0]):
        ii, jj, kk = np.meshgrid(*[np.arange(c0[t, a], c1[t, a] + 1) for a in range(3)], indexing="ij")
        keys.append(((ii * n[1] + jj) * n[2] + kk).ravel())
        tris.append(np.full(ii.size, t))
    keys = np.concatenate(keys) if keys else np.zeros(0, np.int64)
    tris = np.concatenate(tris) if tris else np.zeros(0, np.int64)
    order = np.lexsort((tris, keys))
    start = np.zeros(int(np.prod(n)) + 1, np.int64)
    np.add.at(start, keys + 1, 1)
    return np.cumsum(start), tris[order].astype(np.int32)


@nb.njit(cache=True, error_model="numpy", inline="always")
def _ray_tri(v, f, t, ox, oy, oz, dx, dy, dz):  # pragma: no cover - compiled
    """Moller-Trumbore without the division until a hit: the ray parameter s of the hit of
    o + s d on triangle t, inf when it misses (or lies in the triangle's plane); the
    barycentric tests on the products scaled by det, BARY_SLACK wide."""
    a = f[t, 0]
    b = f[t, 1]
    c = f[t, 2]
    ax = v[a, 0]
    ay = v[a, 1]
    az = v[a, 2]
    e1x = v[b, 0] - ax
    e1y = v[b, 1] - ay
    e1z = v[b, 2] - az
    e2x = v[c, 0] - ax
    e2y = v[c, 1] - ay
    e2z = v[c, 2] - az
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return np.inf
    sg = 1.0 if det > 0.0 else -1.0
    ad = det * sg
    tx = ox - ax
    ty = oy - ay
    tz = oz - az
    u = (tx * px + ty * py + tz * pz) * sg
    if u < -BARY_SLACK * ad or u > (1.0 + BARY_SLACK) * ad:
        return np.inf
    qx = ty * e1z - tz * e1y
    qy = tz * e1x - tx * e1z
    qz = tx * e1y - ty * e1x
    w = (dx * qx + dy * qy + dz * qz) * sg
    if w < -BARY_SLACK * ad or u + w > (1.0 + BARY_SLACK) * ad:
        return np.inf
    return (e2x * qx + e2y * qy + e2z * qz) / det


@nb.njit(cache=True, error_model="numpy", inline="always")
def _face_cross(v, f, t):  # pragma: no cover - compiled
    """(b - a) x (c - a) of face t = (a, b, c) (v (V, 3) float64, f (F, 3) int): the outward
    normal (by the winding) times twice the area."""
    a = f[t, 0]
    b = f[t, 1]
    c = f[t, 2]
    e1x = v[b, 0] - v[a, 0]
    e1y = v[b, 1] - v[a, 1]
    e1z = v[b, 2] - v[a, 2]
    e2x = v[c, 0] - v[a, 0]
    e2y = v[c, 1] - v[a, 1]
    e2z = v[c, 2] - v[a, 2]
    return e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x


@nb.njit(cache=True, error_model="numpy", inline="always")
def _tri_cos(v, f, t, dx, dy, dz):  # pragma: no cover - compiled
    """Cosine of triangle t's outward normal (by its winding: (b - a) x (c - a)) against d."""
    cx, cy, cz = _face_cross(v, f, t)
    ln = math.sqrt(cx * cx + cy * cy + cz * cz)
    return (cx * dx + cy * dy + cz * dz) / ln if ln > 0.0 else 0.0


@nb.njit(cache=True, error_model="numpy")
def _planes(v, f, lo, cap, out):  # pragma: no cover - compiled
    """Per triangle its plane into out (F, 4) float32, in coordinates from lo (3,): the unit
    normal (b - a) x (c - a) / |..| and its offset, the normal's dot product with a - lo,
    each rounded to float32; zeros (never passed over) for a degenerate triangle and for one
    whose corners lie more than cap from zero on its rounded plane (a sliver, whose normal
    rounding tilts). Returns the rounded planes' reach: the largest |n . (x - lo) - d| over
    the corners x of every triangle with a plane, in float64, a millionth larger; the plane
    function is affine, so no point of such a triangle lies farther than that from zero."""
    dev = 0.0
    for t in range(f.shape[0]):
        a = f[t, 0]
        nx, ny, nz = _face_cross(v, f, t)
        ln = math.sqrt(nx * nx + ny * ny + nz * nz)
        if ln == 0.0:
            out[t, 0] = out[t, 1] = out[t, 2] = out[t, 3] = 0.0
            continue
        out[t, 0] = nx / ln
        out[t, 1] = ny / ln
        out[t, 2] = nz / ln
        out[t, 3] = (nx * (v[a, 0] - lo[0]) + ny * (v[a, 1] - lo[1]) + nz * (v[a, 2] - lo[2])) / ln
        e = 0.0
        for k in range(3):
            w = f[t, k]
            e = max(e, abs(np.float64(out[t, 0]) * (v[w, 0] - lo[0]) + np.float64(out[t, 1]) * (v[w, 1] - lo[1])
                           + np.float64(out[t, 2]) * (v[w, 2] - lo[2]) - np.float64(out[t, 3])))
        if not e <= cap:
            out[t, 0] = out[t, 1] = out[t, 2] = out[t, 3] = 0.0
            continue
        dev = max(dev, e)
    return dev * (1.0 + 1e-6)


def planes_np(v: np.ndarray, f: np.ndarray, lo: np.ndarray, cap: float) -> tuple[np.ndarray, float]:
    """numpy twin of :func:`_planes`: (planes (F, 4) float32, reach)."""
    v = np.asarray(v, np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2 = b - a, c - a
    n = np.stack([e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1], e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2],
                  e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]], axis=1)
    ln = np.sqrt(n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1] + n[:, 2] * n[:, 2])
    ok = ln > 0
    out = np.zeros((f.shape[0], 4), np.float32)
    r = a - lo
    out[ok, :3] = n[ok] / ln[ok, None]
    out[ok, 3] = (n[ok, 0] * r[ok, 0] + n[ok, 1] * r[ok, 1] + n[ok, 2] * r[ok, 2]) / ln[ok]
    p = out.astype(np.float64)
    e = np.zeros(f.shape[0])
    for k in range(3):
        x = v[f[:, k]] - lo
        e = np.maximum(e, np.abs(p[:, 0] * x[:, 0] + p[:, 1] * x[:, 1] + p[:, 2] * x[:, 2] - p[:, 3]))
    far = ok & ~(e <= cap)
    out[far] = 0.0
    keep = ok & ~far
    return out, float(e[keep].max(initial=0.0)) * (1.0 + 1e-6)


@nb.njit(cache=True, error_model="numpy")
def _dda_axis(lo, i, h, o, d):  # pragma: no cover - compiled
    """One axis of the 3D-DDA walk of o + s d through cells of size h from lo, starting in cell
    i: (step -1/0/+1, s at the next cell face, s per cell); (0, inf, inf) when d is 0."""
    if d > 0.0:
        return 1, (lo + (i + 1) * h - o) / d, h / d
    if d < 0.0:
        return -1, (lo + i * h - o) / d, -h / d
    return 0, np.inf, np.inf


@nb.njit(cache=True, error_model="numpy")
def _first_hit(v, f, pl, reach, sph, start, items, lo, h, n, ox, oy, oz, dx, dy, dz, smin, smax):  # pragma: no cover
    """The nearest hit of the ray o + s d with smin < s <= smax: (s, cosine of the hit
    triangle, :func:`_tri_cos`), (inf, 0) when there is none; a 3D-DDA walk over the cells
    (Amanatides and Woo) that stops at the first cell whose far side lies beyond the best
    hit, or beyond smax. A triangle whose plane (pl (F, 4) float32 in coordinates from lo,
    :func:`_planes`) the segment up to min(best hit, smax) stays more than 1e-9 h + reach
    (the float32 planes' reach, from :func:`_planes`) clear of, on one side, or whose bounding
    sphere (sph (F, 4) float32, :func:`_spheres`) it passes more than 1e-9 h outside of, is
    passed over without the ray-triangle test (the same hits: a hit lies on the segment, in
    the triangle up to BARY_SLACK, and the sphere's radius is a millionth larger; but for a
    ray in a triangle's plane, where the ray-triangle test's determinant is rounding noise
    and its "hit" lies far outside the triangle: the sphere drops that one, once the
    segment is finite). d need not be unit: the segment's nearest point to a centre is
    taken at (e . d) / (d . d)."""
    i = min(max(int(math.floor((ox + smin * dx - lo[0]) / h)), 0), n[0] - 1)
    j = min(max(int(math.floor((oy + smin * dy - lo[1]) / h)), 0), n[1] - 1)
    k = min(max(int(math.floor((oz + smin * dz - lo[2]) / h)), 0), n[2] - 1)
    si, ni, di = _dda_axis(lo[0], i, h, ox, dx)
    sj, nj, dj = _dda_axis(lo[1], j, h, oy, dy)
    sk, nk, dk = _dda_axis(lo[2], k, h, oz, dz)
    best = np.inf
    tri = -1
    tol = 1e-9 * h
    ptol = tol + reach
    rx = ox - lo[0]   # the ray's start from lo, where the planes are
    ry = oy - lo[1]
    rz = oz - lo[2]
    idd = 1.0 / (dx * dx + dy * dy + dz * dz)   # d need not be unit (1 / |d|^2, once per ray)
    while True:
        c = (i * n[1] + j) * n[2] + k
        seg = min(best, smax)
        for r in range(start[c], start[c + 1]):
            t = items[r]
            if seg < np.inf:   # the segment o .. o + seg d on one side of the plane, clear of it: no hit
                px = np.float64(pl[t, 0])
                py = np.float64(pl[t, 1])
                pz = np.float64(pl[t, 2])
                da = px * rx + py * ry + pz * rz - np.float64(pl[t, 3])
                de = da + seg * (px * dx + py * dy + pz * dz)
                if (da > ptol and de > ptol) or (da < -ptol and de < -ptol):
                    continue
                ex = np.float64(sph[t, 0]) - ox   # the segment's nearest point to the sphere's centre (_seg_d2)
                ey = np.float64(sph[t, 1]) - oy
                ez = np.float64(sph[t, 2]) - oz
                w = min(max((ex * dx + ey * dy + ez * dz) * idd, 0.0), seg)
                ex -= w * dx
                ey -= w * dy
                ez -= w * dz
                rr = np.float64(sph[t, 3]) + tol
                if ex * ex + ey * ey + ez * ez > rr * rr:
                    continue
            s = _ray_tri(v, f, t, ox, oy, oz, dx, dy, dz)
            if smin < s < best and s <= smax:
                best = s
                tri = t
                seg = s
        far = min(ni, min(nj, nk))
        if best <= far or far > smax:
            break
        if ni == far:
            i += si
            ni += di
            if i < 0 or i >= n[0]:
                break
        elif nj == far:
            j += sj
            nj += dj
            if j < 0 or j >= n[1]:
                break
        else:
            k += sk
            nk += dk
            if k < 0 or k >= n[2]:
                break
    return best, (_tri_cos(v, f, tri, dx, dy, dz) if tri >= 0 else 0.0)


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _chords(tk, ntasks, v, f, pl, reach, sph, start, items, lo, h, n, org, dirs, smax, graze_cos, tries, eps, out):  # pragma: no cover
    """Per ray (org (R, 3), dirs (R, 3) unit) the parameter of its exit into out (R,): the
    first hit past 0 that the ray meets at a cosine of at least graze_cos, going past at
    most tries hits that it grazes (each next one searched from eps beyond the last);
    inf when there is no such hit within smax. Task tk of ntasks: a contiguous share of the rays."""
    m = org.shape[0]
    for q in range(m * tk // ntasks, m * (tk + 1) // ntasks):
        s0 = 0.0
        res = np.inf
        for k in range(tries + 1):
            s, cs = _first_hit(v, f, pl, reach, sph, start, items, lo, h, n, org[q, 0], org[q, 1], org[q, 2],
                               dirs[q, 0], dirs[q, 1], dirs[q, 2], s0, smax)
            if s == np.inf:
                break
            if k < tries and cs < graze_cos:
                s0 = s + eps
                continue
            res = s
            break
        out[q] = res


@nb.njit(cache=True, error_model="numpy")
def _vertex_sums(v, f, n, area):  # pragma: no cover - compiled
    """Per vertex the sum of its faces' cross products (b - a) x (c - a) into n (V, 3) and of
    a sixth of their lengths (a third of each face's area) into area (V,), face by face."""
    for t in range(f.shape[0]):
        cx, cy, cz = _face_cross(v, f, t)
        w = math.sqrt(cx * cx + cy * cy + cz * cz) / 6.0
        for k in range(3):
            x = f[t, k]
            n[x, 0] += cx
            n[x, 1] += cy
            n[x, 2] += cz
            area[x] += w


def vertex_frames(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit outward vertex normals (V, 3) float64, the area-weighted sum of the incident
    faces' normals, zero for an unreferenced vertex; vertex areas (V,) float64, a third of
    each incident face's area) in one pass; numba twin of
    :func:`qjulia.meshing.printprep.vertex_normals` and :func:`~qjulia.meshing.printprep.vertex_areas`."""
    v = np.ascontiguousarray(v, np.float64)
    n = np.zeros((v.shape[0], 3))
    area = np.zeros(v.shape[0])
    if f.shape[0]:
        _vertex_sums(v, np.ascontiguousarray(f), n, area)
    ln = row_norms(n)[:, None]
    np.divide(n, ln, out=n, where=ln > 0)
    return n, area


class ChordGrid:
    """Triangles (v (V, 3), f (F, 3)) binned into a dense uniform grid of cells of edge h
    (default CHORD_CELL_EDGES mean edge lengths, the mean over every k-th face, at most
    EDGE_SAMPLE of them; at most MAX_CHORD_CELLS cells) over their
    bounding box (lo, extent (3,) float64: :func:`qjulia.meshing.arrays.bounds` of v);
    :meth:`exits` casts rays through it (float64, exact up to rounding: the walk visits every
    cell the ray crosses up to the nearest hit)."""

    def __init__(self, v: np.ndarray, f: np.ndarray, *, cell: float | None = None):
        self.v = np.ascontiguousarray(v, np.float64)
        self.f = np.ascontiguousarray(f, np.int32)
        if self.f.shape[0] == 0:
            raise ValueError("ChordGrid: no triangles")
        lo, hi = bounds(self.v)
        if cell is None:   # the mean edge of at most EDGE_SAMPLE faces, evenly strided (a cell size only)
            fs = self.f[::max(1, -(-self.f.shape[0] // EDGE_SAMPLE))]
            e = self.v[fs[:, 1]] - self.v[fs[:, 0]]
            cell = CHORD_CELL_EDGES * float(np.sqrt((e * e).sum(axis=1)).mean())
            del e, fs
        h = max(float(cell), float((hi - lo).max()) * 1e-9, 1e-300)
        while True:
            n = np.floor((hi - lo) / h).astype(np.int64) + 1
            if int(np.prod(n)) <= MAX_CHORD_CELLS:
                break
            h *= 1.05 * (float(np.prod(n)) / MAX_CHORD_CELLS) ** (1.0 / 3.0)
        self.lo, self.h, self.n = lo.astype(np.float64), h, n
        self.extent = (hi - lo).astype(np.float64)   # (3,) of the vertices' bounds (:func:`extent` of v)
        from ..fractal.packets import _run, get_num_threads
        slabs = max(1, min(get_num_threads(), int(n[0])))
        cut = slab_cuts(self.v, self.f, self.lo, h, n, slabs)
        ncell = int(np.prod(n))
        start = np.zeros(ncell + 1, np.int32)   # the counts, then each cell's end, then its start
        _run(_bin_slab, slabs, slabs, self.v, self.f, self.lo, h, n, cut, start, np.empty(0, np.int32), False)
        if int(start.sum(dtype=np.int64)) > START32_PAIRS:   # (never at 1024: 2^31 pairs are ~800 M faces)
            start = start.astype(np.int64)
        self.start = start
        np.cumsum(self.start[:ncell], out=self.start[:ncell])
        self.start[ncell] = self.start[ncell - 1]
        self.items = np.empty(self.start[ncell], np.int32)
        self.planes = np.empty((self.f.shape[0], 4), np.float32)   # float32: culling only, widened by reach
        self.spheres = np.empty((self.f.shape[0], 4), np.float32)   # float32, rounded to still hold each triangle
        reach = np.zeros(1)
        _run(_grid_fill, slabs + 2, slabs, self.v, self.f, self.lo, h, n, cut, self.start, self.items,
             PLANE_CAP * h, self.planes, self.spheres, reach)
        self.reach = float(reach[0])

    def exits(self, org: np.ndarray, dirs: np.ndarray, *, smax: float = np.inf, graze_cos: float = 0.0,
              tries: int = 0, eps: float = 0.0) -> np.ndarray:
        """Ray parameter (R,) float64 of each ray's exit (org (R, 3), dirs (R, 3) unit
        vectors, the units of v): the first hit past 0 met at a cosine of at least
        graze_cos (the triangle's outward normal, by its winding, against the ray), past
        at most tries grazing hits (each next one searched from eps beyond the last); the
        last hit when every one grazes; inf where no hit lies within smax."""
        org = np.ascontiguousarray(org, np.float64).reshape(-1, 3)
        dirs = np.ascontiguousarray(dirs, np.float64).reshape(-1, 3)
        out = np.empty(org.shape[0])
        if org.shape[0]:
            from ..fractal.packets import _run
            nt = _tasks(org.shape[0])
            _run(_chords, nt, nt, self.v, self.f, self.planes, self.reach, self.spheres, self.start, self.items, self.lo, self.h, self.n, org, dirs,
                 float(smax), float(graze_cos), int(tries), float(eps), out)
        return out


def ray_exits_np(org: np.ndarray, dirs: np.ndarray, v: np.ndarray, f: np.ndarray, *, smax: float = np.inf,
                 graze_cos: float = 0.0, tries: int = 0, eps: float = 0.0, chunk: int = 64) -> np.ndarray:
    """numpy twin of :meth:`ChordGrid.exits`: every ray against every triangle (small
    meshes only: R x F work), the same Moller-Trumbore test and the same grazing rule."""
    org = np.asarray(org, np.float64).reshape(-1, 3)
    dirs = np.asarray(dirs, np.float64).reshape(-1, 3)
    v = np.asarray(v, np.float64)
    a = v[f[:, 0]]
    e1, e2 = v[f[:, 1]] - a, v[f[:, 2]] - a
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    out = np.full(org.shape[0], np.inf)
    for s in range(0, org.shape[0], chunk):
        o, d = org[s:s + chunk, None, :], dirs[s:s + chunk, None, :]       # (m, 1, 3) against (F, 3)
        p = np.cross(d, e2[None])
        det = (e1[None] * p).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = o - a[None]
            u = (tv * p).sum(-1) * inv
            q = np.cross(tv, e1[None])
            w = (d * q).sum(-1) * inv
            par = (e2[None] * q).sum(-1) * inv
            cos = -det / area[None]
            ok = ((det != 0) & (u >= -BARY_SLACK) & (u <= 1 + BARY_SLACK) & (w >= -BARY_SLACK)
                  & (u + w <= 1 + BARY_SLACK) & (par <= smax))
        par = np.where(ok, par, np.inf)
        for r in range(par.shape[0]):
            s0 = 0.0
            for k in range(tries + 1):
                cand = np.flatnonzero(par[r] > s0)
                if cand.size == 0:
                    break
                i = cand[np.argmin(par[r, cand])]
                if k < tries and cos[r, i] < graze_cos:
                    s0 = par[r, i] + eps
                    continue
                out[s + r] = par[r, i]
                break
    return out
