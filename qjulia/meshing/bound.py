"""Certified upper bounds of the two one-sided Hausdorff distances between a raw mesh R and
its simplification S (the simplifier's acceptance test).

Point samples (vertices, centroids, edge midpoints) give a LOWER bound of a one-sided
maximum only: on the simplifier's meshes the distance inside a triangle ran 8-25 % over the
samples' maximum. Each bound here is an upper bound of

    max over x in A of d(x, B)      (A, B the surfaces; d Euclidean; units of the vertices)

made of per-face bounds, each resting on one of three facts:

1. Coverage by projection (both ways). For a face T of A with unit normal n, project onto
   T's plane (pi) a patch M of B's triangles: those with a corner in one of T's groups.
   Groups tie the meshes through the collapse: raw -> simplified, a raw face's groups are
   the simplified vertices its corners were collapsed into (``vmap``) and M the simplified
   faces around them; simplified -> raw, a simplified face's groups are its corners and M
   the raw faces with a corner collapsed into one of them. For t in M and x in
   P_t = pi(t) cap T (a convex polygon: the projected triangle clipped by T in 2-D),
   d(x, B) <= d(x, t), and x -> d(x, t) is convex (the distance to a convex set), so its
   max over P_t is at P_t's corners. Those corners' values bound max over T of d(., B)
   once the P_t cover T. Coverage is proved by degree: for the 2-chain M (every directed edge of B with an end
   in T's groups balanced by its reverse: checked, :func:`open_groups`; where not, T goes
   to the fallback), the signed count
   of triangles of M whose projection holds x equals the winding number of
   pi(boundary of M) around x, constant over T when pi(boundary of M) misses T; and
   integrating over T, sum over t of signed area(P_t) = w * area(T). So: every edge of M
   that can be on its boundary (neither end in T's groups: a superset of the true
   boundary, since every face of B on a balanced edge with an end in them is in M) projects clear of
   T by the margin, and |sum of signed clipped areas| >= area(T) / 2, give w != 0: every
   point of T lies in some P_t. A face not covered so gets a second try with its patch one
   ring wider across its edges (:func:`ring_groups`). A projection that folds (degree -1 and +1 layers) is still
   covered; a far layer only loosens the bound.

2. Convexity against single triangles, cut in four (the fallback, both ways): for one
   triangle s of B, max over a triangle P of d(x, B) <= max over P's corners of d(c, s).
   A face where coverage is not shown (a patch too small for it, its boundary over it, a
   degenerate face), or whose coverage bound is over ``floor + eps``, is bounded by
   :func:`convex_bounds` (candidates: B's triangles within ``reach`` of the part, from a
   :class:`TriangleGrid`; the part cut in four at its edge midpoints while its bound is
   over floor + eps and over its centroid's distance + eps, to MAX_DEPTH cuts), and the
   smaller of the two bounds kept (both are true bounds).

3. Lipschitz (a part with no candidate within reach): d(., B) is 1-Lipschitz, so the
   exact distance at the centroid plus the part's radius about it.

Floating point: every distance and projection is float64; the coverage margin and the
slack added to both results are SLACK_REL times the larger bounding-box extent of the two
meshes (rounding errors here are ~1e-15 of it; the distance is 1-Lipschitz, so corners
misplaced by rounding move a bound by no more than their displacement).

Kernels run in tasks over contiguous shares of the faces (:func:`qjulia.fractal.packets._run`):
each face's bound depends on nothing else, so any thread count gives the same numbers.
Numpy twins: :func:`cover_bounds_np`, :func:`convex_bounds_np`,
:func:`hausdorff_bounds_np`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from .distance import TriangleGrid, _lookup, _pt_tri_d2, point_triangle_np

__all__ = ["Bounds", "hausdorff_bounds", "hausdorff_bounds_np", "cover_bounds",
           "cover_bounds_np", "convex_bounds", "convex_bounds_np", "patch_faces", "SLACK_REL", "MAX_DEPTH"]

#: the rounding slack (and the coverage margin), relative to the meshes' bounding-box extent
SLACK_REL = 1e-9
#: cuts of a triangle at most in :func:`convex_bounds` (4^MAX_DEPTH parts); past it the bound stands
MAX_DEPTH = 8
#: tasks of the kernels (a fixed count: any thread count gives the same numbers)
TASKS = 16
#: steps an edge of the lattice whose exact distances raise the stop rule's floor (:func:`_settle`)
FLOOR_STEPS = 8
#: a face is degenerate for the coverage test when its doubled area is under
#: this fraction of its first edge squared
FLAT = 1e-9


# ----------------------------------------------------------------------------
# convexity helper

@nb.njit(cache=True, error_model="numpy", inline="always")
def _corner_max2(p, v, f, s, best):  # pragma: no cover - compiled
    """max over the corners p (3, 3) of the squared distance to triangle s of (v, f), left
    early (at a value >= best) once it reaches best."""
    a = f[s, 0]
    b = f[s, 1]
    c = f[s, 2]
    m = 0.0
    for k in range(3):
        d2 = _pt_tri_d2(p[k, 0], p[k, 1], p[k, 2], v[a, 0], v[a, 1], v[a, 2], v[b, 0], v[b, 1], v[b, 2],
                        v[c, 0], v[c, 1], v[c, 2])
        m = max(m, d2)
        if m >= best:
            break
    return m


# ----------------------------------------------------------------------------
# 2. simplified -> raw: coverage of each simplified face by the projection of a raw patch

@nb.njit(cache=True, error_model="numpy")
def _patch_faces(f, vmap, ns, start, items):  # pragma: no cover - compiled
    """Counting sort: items[start[g]:start[g + 1]] the faces t of f (ascending) with a corner
    i such that vmap[i] == g, each once per g; start (ns + 1,) filled here."""
    nf = f.shape[0]
    cnt = np.zeros(ns + 1, np.int64)
    for t in range(nf):
        g0 = vmap[f[t, 0]]
        g1 = vmap[f[t, 1]]
        g2 = vmap[f[t, 2]]
        cnt[g0 + 1] += 1
        if g1 != g0:
            cnt[g1 + 1] += 1
        if g2 != g0 and g2 != g1:
            cnt[g2 + 1] += 1
    for g in range(ns):
        cnt[g + 1] += cnt[g]
    for g in range(ns + 1):
        start[g] = cnt[g]
    for t in range(nf):
        g0 = vmap[f[t, 0]]
        g1 = vmap[f[t, 1]]
        g2 = vmap[f[t, 2]]
        items[cnt[g0]] = t
        cnt[g0] += 1
        if g1 != g0:
            items[cnt[g1]] = t
            cnt[g1] += 1
        if g2 != g0 and g2 != g1:
            items[cnt[g2]] = t
            cnt[g2] += 1


def patch_faces(f: np.ndarray, vmap: np.ndarray, ns: int) -> tuple[np.ndarray, np.ndarray]:
    """(start (ns + 1,) int64, items int32): items[start[g]:start[g + 1]] are the faces of f
    (F, 3) with a corner i collapsed into g (vmap (V,) int, 0 <= vmap < ns), ascending."""
    f = np.ascontiguousarray(f, np.int32)
    vmap = np.ascontiguousarray(vmap, np.int64)
    start = np.empty(ns + 1, np.int64)
    items = np.empty(3 * f.shape[0], np.int32)
    _patch_faces(f, vmap, int(ns), start, items)
    return start, items[:start[ns]]


@nb.njit(cache=True, error_model="numpy", inline="always")
def _clip_half(px, py, n, qx, qy, ex0, ey0, ex1, ey1):  # pragma: no cover - compiled
    """Sutherland-Hodgman: the polygon px, py (n corners) clipped to the left of the
    directed line (ex0, ey0) -> (ex1, ey1), into qx, qy; returns its corner count."""
    dx = ex1 - ex0
    dy = ey1 - ey0
    m = 0
    if n == 0:
        return 0
    sx = px[n - 1]
    sy = py[n - 1]
    gs = dx * (sy - ey0) - dy * (sx - ex0)
    for i in range(n):
        cx = px[i]
        cy = py[i]
        gc = dx * (cy - ey0) - dy * (cx - ex0)
        if gc >= 0.0:
            if gs < 0.0:
                w = gs / (gs - gc)
                qx[m] = sx + w * (cx - sx)
                qy[m] = sy + w * (cy - sy)
                m += 1
            qx[m] = cx
            qy[m] = cy
            m += 1
        elif gs >= 0.0:
            w = gs / (gs - gc)
            qx[m] = sx + w * (cx - sx)
            qy[m] = sy + w * (cy - sy)
            m += 1
        sx = cx
        sy = cy
        gs = gc
    return m


@nb.njit(cache=True, error_model="numpy", inline="always")
def _touches(ux, uy, wx, wy, sx, sy, ex, ey, margin):  # pragma: no cover - compiled
    """Whether the segment u -> w comes within `margin` of the triangle sx, sy (3,)
    (counter-clockwise; ex, ey (3,) its edges k -> k + 1 as unit vectors), by clipping the
    segment to the triangle's edges each moved out by margin."""
    lo = 0.0
    hi = 1.0
    for k in range(3):
        g0 = ex[k] * (uy - sy[k]) - ey[k] * (ux - sx[k]) + margin
        g1 = ex[k] * (wy - sy[k]) - ey[k] * (wx - sx[k]) + margin
        if g0 < 0.0 and g1 < 0.0:
            return False
        if g0 < 0.0:
            lo = max(lo, -g0 / (g1 - g0))
        elif g1 < 0.0:
            hi = min(hi, g0 / (g0 - g1))
    return lo <= hi


@nb.njit(cache=True, error_model="numpy", inline="always")
def _member(ga, T, n, w):  # pragma: no cover - compiled
    """Whether w (>= 0) is one of the first n groups ga[T, :n]."""
    for j in range(n):
        if ga[T, j] == w:
            return True
    return False


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _cover(tk, ntasks, va, fa, ga, vb, fb, gb, pstart, pitems, margin, ub, ok):  # pragma: no cover - compiled
    """Task tk of ntasks (a contiguous share of A's faces fa): ok[T] whether the projection
    onto T's plane of T's patch of B (the faces pitems[pstart[g]:pstart[g + 1]] of the
    groups g = ga[T, :] (K of them, -1: none), each face once) provably covers T (module docstring, 1.); ub[T]
    the largest distance from a corner of a clipped polygon P_t to its triangle t of B (a
    bound of max over T of d(x, B) where ok[T]); gb (VB,): the group of each vertex of B."""
    m = fa.shape[0]
    px = np.empty(3)
    py = np.empty(3)
    qx = np.empty(12)
    qy = np.empty(12)
    rx = np.empty(12)
    ry = np.empty(12)
    sx = np.empty(3)
    sy = np.empty(3)
    ex = np.empty(3)
    ey = np.empty(3)
    K = ga.shape[1]
    for T in range(m * tk // ntasks, m * (tk + 1) // ntasks):
        ok[T] = False
        ub[T] = np.inf
        a = fa[T, 0]
        ox = va[a, 0]
        oy = va[a, 1]
        oz = va[a, 2]
        e1x = va[fa[T, 1], 0] - ox
        e1y = va[fa[T, 1], 1] - oy
        e1z = va[fa[T, 1], 2] - oz
        fx = va[fa[T, 2], 0] - ox
        fy = va[fa[T, 2], 1] - oy
        fz = va[fa[T, 2], 2] - oz
        ln = math.sqrt(e1x * e1x + e1y * e1y + e1z * e1z)
        nx = e1y * fz - e1z * fy
        ny = e1z * fx - e1x * fz
        nz = e1x * fy - e1y * fx
        nn = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not (ln > 0.0 and nn > FLAT * ln * ln):
            continue
        e1x /= ln
        e1y /= ln
        e1z /= ln
        nx /= nn
        ny /= nn
        nz /= nn
        e2x = ny * e1z - nz * e1y
        e2y = nz * e1x - nx * e1z
        e2z = nx * e1y - ny * e1x
        sx[0] = 0.0
        sy[0] = 0.0
        sx[1] = ln
        sy[1] = 0.0
        sx[2] = fx * e1x + fy * e1y + fz * e1z
        sy[2] = fx * e2x + fy * e2y + fz * e2z
        area = 0.5 * ln * sy[2]
        for k in range(3):
            ex[k] = sx[(k + 1) % 3] - sx[k]
            ey[k] = sy[(k + 1) % 3] - sy[k]
            le = math.sqrt(ex[k] * ex[k] + ey[k] * ey[k])
            ex[k] /= le
            ey[k] /= le
        bx0 = min(0.0, sx[2]) - margin
        bx1 = max(ln, sx[2]) + margin
        by1 = sy[2] + margin
        good = True
        total = 0.0
        worst = 0.0
        for gi in range(K):
            g = ga[T, gi]
            if g < 0 or _member(ga, T, gi, g):
                continue
            for r in range(pstart[g], pstart[g + 1]):
                t = pitems[r]
                i0 = fb[t, 0]
                i1 = fb[t, 1]
                i2 = fb[t, 2]
                # listed under an earlier group of T already
                if (_member(ga, T, gi, gb[i0]) or _member(ga, T, gi, gb[i1]) or _member(ga, T, gi, gb[i2])):
                    continue
                for k in range(3):
                    i = fb[t, k]
                    dx = vb[i, 0] - ox
                    dy = vb[i, 1] - oy
                    dz = vb[i, 2] - oz
                    px[k] = dx * e1x + dy * e1y + dz * e1z
                    py[k] = dx * e2x + dy * e2y + dz * e2z
                if (max(px[0], max(px[1], px[2])) < bx0 or min(px[0], min(px[1], px[2])) > bx1
                        or max(py[0], max(py[1], py[2])) < -margin or min(py[0], min(py[1], py[2])) > by1):
                    continue
                # the edges that can bound the patch (neither end in T's groups) stay clear of T
                for k in range(3):
                    if not _member(ga, T, K, gb[fb[t, k]]) and not _member(ga, T, K, gb[fb[t, (k + 1) % 3]]):
                        if _touches(px[k], py[k], px[(k + 1) % 3], py[(k + 1) % 3], sx, sy, ex, ey, margin):
                            good = False
                            break
                if not good:
                    break
                for k in range(3):
                    qx[k] = px[k]
                    qy[k] = py[k]
                n = 3
                n = _clip_half(qx, qy, n, rx, ry, sx[0], sy[0], sx[1], sy[1])
                n = _clip_half(rx, ry, n, qx, qy, sx[1], sy[1], sx[2], sy[2])
                n = _clip_half(qx, qy, n, rx, ry, sx[2], sy[2], sx[0], sy[0])
                s2 = 0.0
                for k in range(n):
                    kk = (k + 1) % n
                    s2 += rx[k] * ry[kk] - rx[kk] * ry[k]
                    X = ox + rx[k] * e1x + ry[k] * e2x
                    Y = oy + rx[k] * e1y + ry[k] * e2y
                    Z = oz + rx[k] * e1z + ry[k] * e2z
                    d2 = _pt_tri_d2(X, Y, Z, vb[i0, 0], vb[i0, 1], vb[i0, 2], vb[i1, 0], vb[i1, 1], vb[i1, 2],
                                    vb[i2, 0], vb[i2, 1], vb[i2, 2])
                    worst = max(worst, d2)
                total += 0.5 * s2
            if not good:
                break
        if good and abs(total) >= 0.5 * area:
            ok[T] = True
            ub[T] = math.sqrt(worst)


def open_groups(fb: np.ndarray, gb: np.ndarray, ngroups: int) -> np.ndarray:
    """(ngroups,) bool: the groups gb (VB,) int of the ends of B's unbalanced directed edges
    (fb (FB, 3): an edge u -> v whose count differs from that of v -> u: a hole, a
    boundary, a flipped face). The coverage proof (module docstring, 1.) needs every edge of
    a patch with an end in the face's groups balanced (all of B's faces on such an edge are
    in the patch, so it leaves the patch's boundary only then); a face with one of these
    groups goes to the fallback, which needs no closure. One sort of the 3 FB edges."""
    fb = np.asarray(fb, np.int64)
    bad = np.zeros(int(ngroups), np.bool_)
    if fb.shape[0] == 0:
        return bad
    src, dst = fb.reshape(-1), np.roll(fb, -1, axis=1).reshape(-1)
    nv = int(fb.max()) + 1
    lo, hi = np.minimum(src, dst), np.maximum(src, dst)
    key, inv = np.unique(lo * nv + hi, return_inverse=True)
    net = np.bincount(inv.reshape(-1), weights=np.where(src < dst, 1.0, -1.0), minlength=key.size)
    ends = np.concatenate([key[net != 0] // nv, key[net != 0] % nv])
    bad[np.asarray(gb, np.int64)[ends]] = True
    return bad


def _closure(ub: np.ndarray, ok: np.ndarray, ga: np.ndarray, fb, gb) -> None:
    """In place: faces of A with a group in :func:`open_groups` of B not covered (ub inf)."""
    ng = int(max(ga.max(initial=-1), np.asarray(gb).max(initial=-1))) + 1
    bad = np.append(open_groups(fb, gb, ng), False)          # index -1 (no group): False
    hit = bad[ga].any(axis=1)
    ok[hit] = False
    ub[hit] = np.inf


def cover_bounds(va: np.ndarray, fa: np.ndarray, ga: np.ndarray, vb: np.ndarray, fb: np.ndarray, gb: np.ndarray, *,
                 margin: float, patch: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per face of A (va (VA, 3), fa (FA, 3)): (ub (FA,) float64, ok (FA,) bool): where ok,
    ub bounds max over the face of the distance to the surface B (vb (VB, 3), fb (FB, 3);
    faces with a group on an unbalanced edge of B are not ok: :func:`open_groups`), by the coverage of the face by the projection of its
    patch of B (module docstring, 1.); inf where not ok. Groups tie the two meshes: ga
    (FA, 3) int, the group of each corner of A's faces, gb (VB,) int, the group of each
    vertex of B (0 <= groups < the group count); the patch of a face: B's faces with a
    corner in one of its groups (ga may be (FA, K), -1 for none; any grouping gives true bounds: it only picks the
    patches). margin > 0: the clearance asked of the patch's boundary (units of the
    vertices). patch: :func:`patch_faces` (fb, gb, groups) when already built."""
    va = np.ascontiguousarray(va, np.float64)
    fa = np.ascontiguousarray(fa, np.int32)
    vb = np.ascontiguousarray(vb, np.float64)
    fb = np.ascontiguousarray(fb, np.int32)
    ga = np.ascontiguousarray(ga, np.int64)
    gb = np.ascontiguousarray(gb, np.int64)
    if patch is None:
        patch = patch_faces(fb, gb, int(max(ga.max(initial=-1), gb.max(initial=-1))) + 1)
    pstart, pitems = patch
    ub = np.empty(fa.shape[0])
    ok = np.zeros(fa.shape[0], np.bool_)
    if fa.shape[0]:
        from ..fractal.packets import _run
        nt = min(TASKS, fa.shape[0])
        _run(_cover, nt, nt, va, fa, ga, vb, fb, gb, pstart, pitems, float(margin), ub, ok)
        _closure(ub, ok, ga, fb, gb)
    return ub, ok


def _clip_np(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The polygon poly (n, 2) clipped to the left of the directed line a -> b (Sutherland-Hodgman)."""
    if len(poly) == 0:
        return poly
    d = b - a
    g = d[0] * (poly[:, 1] - a[1]) - d[1] * (poly[:, 0] - a[0])
    out = []
    for i in range(len(poly)):
        j = i - 1
        s, cpt, gs, gc = poly[j], poly[i], g[j], g[i]
        if gc >= 0.0:
            if gs < 0.0:
                out.append(s + gs / (gs - gc) * (cpt - s))
            out.append(cpt)
        elif gs >= 0.0:
            out.append(s + gs / (gs - gc) * (cpt - s))
    return np.array(out).reshape(-1, 2)


def _touches_np(u, w, tri, margin) -> bool:
    """numpy twin of the kernel's segment test (segment u -> w, triangle tri (3, 2) counter-clockwise)."""
    lo, hi = 0.0, 1.0
    for k in range(3):
        a = tri[k]
        e = tri[(k + 1) % 3] - a
        e = e / math.sqrt(e[0] * e[0] + e[1] * e[1])
        g0 = e[0] * (u[1] - a[1]) - e[1] * (u[0] - a[0]) + margin
        g1 = e[0] * (w[1] - a[1]) - e[1] * (w[0] - a[0]) + margin
        if g0 < 0 and g1 < 0:
            return False
        if g0 < 0:
            lo = max(lo, -g0 / (g1 - g0))
        elif g1 < 0:
            hi = min(hi, g0 / (g0 - g1))
    return lo <= hi


def cover_bounds_np(va, fa, ga, vb, fb, gb, *, margin: float, patch=None) -> tuple[np.ndarray, np.ndarray]:
    """numpy twin of :func:`cover_bounds` (one face at a time; the patches from a dict, patch unused)."""
    va, vb = np.asarray(va, np.float64), np.asarray(vb, np.float64)
    fa, fb = np.asarray(fa, np.int64), np.asarray(fb, np.int64)
    ga, gb = np.asarray(ga, np.int64), np.asarray(gb, np.int64)
    gf = gb[fb]
    groups: dict = {}
    for t in range(fb.shape[0]):
        for g in sorted(set(gf[t].tolist())):
            groups.setdefault(g, []).append(t)
    ub = np.full(fa.shape[0], np.inf)
    ok = np.zeros(fa.shape[0], bool)
    for T in range(fa.shape[0]):
        o = va[fa[T, 0]]
        e1, g2 = va[fa[T, 1]] - o, va[fa[T, 2]] - o
        ln = float(np.sqrt(e1 @ e1))
        nrm = np.cross(e1, g2)
        nn = float(np.sqrt(nrm @ nrm))
        if not (ln > 0.0 and nn > FLAT * ln * ln):
            continue
        e1, n = e1 / ln, nrm / nn
        e2 = np.cross(n, e1)
        tri = np.array([[0.0, 0.0], [ln, 0.0], [g2 @ e1, g2 @ e2]])
        area = 0.5 * ln * tri[2, 1]
        lo, hi = tri.min(axis=0) - margin, tri.max(axis=0) + margin
        # the patch in the kernel's order: by group of T, then ascending, each face once
        gT = [g for g in dict.fromkeys(ga[T].tolist()) if g >= 0]
        order = [t for g in gT for t in groups.get(g, [])]
        seen: set = set()
        good, total, worst = True, 0.0, 0.0
        for t in order:
            if t in seen:
                continue
            seen.add(t)
            q = (vb[fb[t]] - o) @ np.stack([e1, e2], axis=1)                # (3, 2)
            if (q.max(axis=0) < lo).any() or (q.min(axis=0) > hi).any():
                continue
            inside = np.isin(gf[t], gT)
            if any(not inside[k] and not inside[(k + 1) % 3] and _touches_np(q[k], q[(k + 1) % 3], tri, margin)
                   for k in range(3)):
                good = False
                break
            poly = q
            for k in range(3):
                poly = _clip_np(poly, tri[k], tri[(k + 1) % 3])
            if len(poly):
                nxt = np.roll(poly, -1, axis=0)
                total += 0.5 * float((poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1]).sum())
                x3 = o + poly[:, :1] * e1 + poly[:, 1:] * e2
                tt = vb[fb[t]]
                d = point_triangle_np(x3, *(np.repeat(tt[k][None], len(x3), axis=0) for k in range(3)))
                worst = max(worst, float(d.max()))
        if good and abs(total) >= 0.5 * area:
            ok[T], ub[T] = True, worst
    if fa.shape[0]:
        _closure(ub, ok, ga, fb, gb)
    return ub, ok


# ----------------------------------------------------------------------------
# the fallback: convexity against the candidates within reach, cut in four where loose

@nb.njit(cache=True, error_model="numpy", inline="always")
def _cell_span(x0, x1, lo, h, n):  # pragma: no cover - compiled
    i0 = min(max(int(math.floor((x0 - lo) / h)), 0), n - 1)
    i1 = min(max(int(math.floor((x1 - lo) / h)), 0), n - 1)
    return i0, i1


@nb.njit(cache=True, error_model="numpy")
def _bound_part(p, v, f, sph, items, keys, start, stop, mask, lo, h, n, reach):  # pragma: no cover - compiled
    """(convex bound, distance at the centroid) of the triangle p (3, 3) against the
    triangles in the cells its box grown by reach overlaps (inf, inf without one). The
    centroid's distance is exact when at most reach (every triangle within reach is one)."""
    gx = (p[0, 0] + p[1, 0] + p[2, 0]) / 3.0
    gy = (p[0, 1] + p[1, 1] + p[2, 1]) / 3.0
    gz = (p[0, 2] + p[1, 2] + p[2, 2]) / 3.0
    i0, i1 = _cell_span(min(p[0, 0], min(p[1, 0], p[2, 0])) - reach, max(p[0, 0], max(p[1, 0], p[2, 0])) + reach,
                        lo[0], h, n[0])
    j0, j1 = _cell_span(min(p[0, 1], min(p[1, 1], p[2, 1])) - reach, max(p[0, 1], max(p[1, 1], p[2, 1])) + reach,
                        lo[1], h, n[1])
    l0, l1 = _cell_span(min(p[0, 2], min(p[1, 2], p[2, 2])) - reach, max(p[0, 2], max(p[1, 2], p[2, 2])) + reach,
                        lo[2], h, n[2])
    best = np.inf
    dg = np.inf
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            for l in range(l0, l1 + 1):
                s = _lookup(keys, mask, (np.int64(i) * n[1] + j) * n[2] + l)
                if s < 0:
                    continue
                for r in range(start[s], stop[s]):
                    t = items[r]
                    a = f[t, 0]
                    b = f[t, 1]
                    c = f[t, 2]
                    d2 = _pt_tri_d2(gx, gy, gz, v[a, 0], v[a, 1], v[a, 2], v[b, 0], v[b, 1], v[b, 2],
                                    v[c, 0], v[c, 1], v[c, 2])
                    dg = min(dg, d2)
                    best = min(best, _corner_max2(p, v, f, t, best))
    return math.sqrt(best), math.sqrt(dg)


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _convex(tk, ntasks, va, fa, v, f, sph, items, keys, start, stop, mask, lo, h, n, reach, stop_at, eps, maxdepth,
            ub, cuts):  # pragma: no cover - compiled
    """Task tk of ntasks (a contiguous share of the faces fa): ub[T] the largest bound of
    T's parts, cut in four (at the edge midpoints) while a part's bound is over stop_at and
    over its centroid's distance (capped at reach) + eps, to maxdepth cuts; cuts[T] the
    parts."""
    m = fa.shape[0]
    size = 3 * maxdepth + 1          # depth first: at most 3 siblings waiting per level
    stk = np.empty((size, 3, 3))
    dep = np.empty(size, np.int64)
    p = np.empty((3, 3))
    for T in range(m * tk // ntasks, m * (tk + 1) // ntasks):
        for k in range(3):
            for c in range(3):
                stk[0, k, c] = va[fa[T, k], c]
        dep[0] = 0
        top = 1
        worst = 0.0
        parts = 0
        while top > 0:
            top -= 1
            for k in range(3):
                for c in range(3):
                    p[k, c] = stk[top, k, c]
            d = dep[top]
            u, dg = _bound_part(p, v, f, sph, items, keys, start, stop, mask, lo, h, n, reach)
            if u <= stop_at or u - min(dg, reach) <= eps or d >= maxdepth:
                worst = max(worst, u)
                parts += 1
                continue
            for q in range(4):
                for c in range(3):
                    m01 = 0.5 * (p[0, c] + p[1, c])
                    m12 = 0.5 * (p[1, c] + p[2, c])
                    m20 = 0.5 * (p[2, c] + p[0, c])
                    if q == 0:
                        stk[top, 0, c], stk[top, 1, c], stk[top, 2, c] = p[0, c], m01, m20
                    elif q == 1:
                        stk[top, 0, c], stk[top, 1, c], stk[top, 2, c] = m01, p[1, c], m12
                    elif q == 2:
                        stk[top, 0, c], stk[top, 1, c], stk[top, 2, c] = m20, m12, p[2, c]
                    else:
                        stk[top, 0, c], stk[top, 1, c], stk[top, 2, c] = m01, m12, m20
                dep[top] = d + 1
                top += 1
        ub[T] = worst
        cuts[T] = parts


def convex_bounds(va: np.ndarray, fa: np.ndarray, grid_b: TriangleGrid, *, stop: float, eps: float, reach: float,
                  maxdepth: int = MAX_DEPTH) -> tuple[np.ndarray, np.ndarray]:
    """Per face of A (va (V, 3), fa (F, 3)): (ub (F,) float64, parts (F,) int64): an upper
    bound of max over the face of d(x, B) (grid_b: B's :class:`TriangleGrid`) by convexity
    against B's triangles within reach > 0, the face cut in four while a part's bound is
    over `stop` and over its centroid's distance + eps > 0, to maxdepth cuts (module
    docstring, 2.); inf where a part has no candidate (see :func:`_lipschitz`)."""
    va = np.ascontiguousarray(va, np.float64)
    fa = np.ascontiguousarray(fa, np.int32)
    ub = np.zeros(fa.shape[0])
    cuts = np.zeros(fa.shape[0], np.int64)
    if fa.shape[0]:
        from ..fractal.packets import _run
        g = grid_b
        nt = min(TASKS, fa.shape[0])
        _run(_convex, nt, nt, va, fa, g.v, g.f, g.sph, g.items, g.keys, g.start, g.stop, g.mask, g.lo, g.h, g.n,
             float(reach), float(stop), float(eps), int(maxdepth), ub, cuts)
    return ub, cuts


def _cells_np(g: TriangleGrid, box_lo: np.ndarray, box_hi: np.ndarray) -> list:
    """The triangles of the grid's cells that the box overlaps (the kernel's order)."""
    r = [np.clip(np.floor((x - g.lo) / g.h).astype(np.int64), 0, g.n - 1) for x in (box_lo, box_hi)]
    out = []
    for i in range(r[0][0], r[1][0] + 1):
        for j in range(r[0][1], r[1][1] + 1):
            for l in range(r[0][2], r[1][2] + 1):
                s = int(_lookup(g.keys, g.mask, (i * int(g.n[1]) + j) * int(g.n[2]) + l))
                if s >= 0:
                    out.extend(int(t) for t in g.items[g.start[s]:g.stop[s]])
    return out


def convex_bounds_np(va, fa, grid_b: TriangleGrid, *, stop: float, eps: float, reach: float,
                     maxdepth: int = MAX_DEPTH) -> tuple[np.ndarray, np.ndarray]:
    """numpy twin of :func:`convex_bounds` (the same cuts and candidates, one part at a time)."""
    va = np.asarray(va, np.float64)
    fa = np.asarray(fa, np.int64)
    g = grid_b
    ub = np.zeros(fa.shape[0])
    cuts = np.zeros(fa.shape[0], np.int64)
    for T in range(fa.shape[0]):
        stack = [(va[fa[T]].copy(), 0)]
        worst, parts = 0.0, 0
        while stack:
            p, d = stack.pop()
            cand = np.array(_cells_np(g, p.min(axis=0) - reach, p.max(axis=0) + reach), np.int64)
            if cand.size:
                tri = g.v[g.f[cand]]                                      # (C, 3, 3)
                dk = np.stack([point_triangle_np(np.repeat(q[None], len(cand), axis=0), tri[:, 0], tri[:, 1],
                                                 tri[:, 2]) for q in (*p, p.mean(axis=0))])
                u, dg = float(dk[:3].max(axis=0).min()), float(dk[3].min())
            else:
                u, dg = np.inf, np.inf
            if u <= stop or u - min(dg, reach) <= eps or d >= maxdepth:
                worst, parts = max(worst, u), parts + 1
                continue
            m01, m12, m20 = 0.5 * (p[0] + p[1]), 0.5 * (p[1] + p[2]), 0.5 * (p[2] + p[0])
            for q in (np.array([p[0], m01, m20]), np.array([m01, p[1], m12]), np.array([m20, m12, p[2]]),
                      np.array([m01, m12, m20])):
                stack.append((q, d + 1))
        ub[T], cuts[T] = worst, parts
    return ub, cuts


def _lipschitz(va, fa, sel, grid_b: TriangleGrid) -> np.ndarray:
    """The bound (len(sel),) of the faces sel of A from the exact distance at the centroid
    plus the face's radius about it (d(., B) is 1-Lipschitz: module docstring, 3.)."""
    p = np.asarray(va, np.float64)[np.asarray(fa)[sel]]
    g = p.mean(axis=1)
    rad = np.sqrt(((p - g[:, None]) ** 2).sum(axis=2)).max(axis=1)
    return grid_b.distances(g) + rad


# ----------------------------------------------------------------------------
# both ways

@dataclass
class Bounds:
    """Certified bounds of the one-sided Hausdorff distances (units of the vertices).
    ab: max over the raw surface of the distance to the simplified one, ba: the reverse,
    each the largest per-face bound plus `slack`; raw_faces (F,) / simp_faces (F',) float64:
    the per-face bounds (without the slack); covered_raw / covered_simp: faces bounded by
    coverage (the rest by convexity), fallback_raw / fallback_simp: faces sent to
    :func:`convex_bounds`, parts: their parts after cutting; lower: (ab, ba) the stop
    rule's floors: the floors given, raised by exact distances at a lattice on the re-bounded
    faces. Those lattice distances are true lower bounds of the maxima, but the floors given
    need not be (on the qem path the raw vertices' distances are taken under a 0.65
    tolerance, upper bounds of their exact values), so a floor may exceed the true maximum;
    it only moves where cutting stops, never the bounds' validity."""
    ab: float
    ba: float
    slack: float
    raw_faces: np.ndarray = field(repr=False)
    simp_faces: np.ndarray = field(repr=False)
    covered_raw: int = 0
    covered_simp: int = 0
    fallback_raw: int = 0
    fallback_simp: int = 0
    parts: int = 0
    lower: tuple = (0.0, 0.0)


def ring_groups(f: np.ndarray, base: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """(len(sel), 6) int64: for the faces sel of the mesh f (F, 3), the groups base[i] of
    their corners, then of the vertex opposite each edge k -> k + 1 in a face holding the
    reverse edge (a patch one ring wider across the face's edges, for a second try at
    coverage); -1 where no face holds it (an open or flipped edge)."""
    f = np.asarray(f, np.int64)
    base = np.asarray(base, np.int64)
    sel = np.asarray(sel, np.int64)
    if sel.size == 0:
        return np.empty((0, 6), np.int64)
    nv = int(f.max()) + 1
    e_src, e_dst = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)
    key = e_src * nv + e_dst
    order = np.argsort(key, kind="stable")
    ks = key[order]
    rev = (e_dst * nv + e_src)[(sel[:, None] * 3 + np.arange(3)).reshape(-1)]   # wound the other way
    at = np.minimum(np.searchsorted(ks, rev), ks.size - 1)
    pos = order[at]
    opp = f.reshape(-1)[(pos // 3) * 3 + (pos % 3 + 2) % 3]
    g = np.where(ks[at] == rev, base[opp], -1).reshape(-1, 3)
    return np.concatenate([base[f[sel]], g], axis=1)


def nearest_vertex_map(v, vs) -> np.ndarray:
    """(V,) int64: the nearest simplified vertex of each raw vertex (a vertex_map for a
    simplifier that has none; any map gives true bounds)."""
    from scipy.spatial import cKDTree
    return np.asarray(cKDTree(vs).query(v)[1], np.int64)


def _prepare(v, f, vs, fs, vmap):
    v = np.ascontiguousarray(v, np.float64)
    vs = np.ascontiguousarray(vs, np.float64)
    f = np.ascontiguousarray(f, np.int32)
    fs = np.ascontiguousarray(fs, np.int32)
    vmap = nearest_vertex_map(v, vs) if vmap is None else np.ascontiguousarray(vmap, np.int64)
    ext = float(max(np.ptp(v, axis=0).max(), np.ptp(vs, axis=0).max()))
    return v, f, vs, fs, vmap, SLACK_REL * ext


def _settle(u, need, va, fa, grid_b, floor, eps, convex):
    """u (F,) the first bounds of A's faces: those marked `need` bounded again by convexity
    (convex: the kernel or its twin), the smaller kept, infinite parts by Lipschitz. The
    stop rule's floor is raised first to the largest exact distance at the points of a
    barycentric lattice of FLOOR_STEPS steps an edge on those faces (a true lower bound of the maximum: a part under it + eps
    cannot raise the result by more than eps). Returns (u, faces re-bounded, their parts,
    the floor used)."""
    sel = np.flatnonzero(need)
    parts = 0
    if sel.size:
        p = va[fa[sel]]
        pts = np.concatenate([p[:, 0] + (i * (p[:, 1] - p[:, 0]) + j * (p[:, 2] - p[:, 0])) / FLOOR_STEPS
                              for i in range(FLOOR_STEPS + 1) for j in range(FLOOR_STEPS + 1 - i)])
        floor = max(floor, float(grid_b.distances(pts).max()))
        ub, cuts = convex(va, fa[sel], grid_b, stop=floor + eps, eps=eps, reach=floor + eps)
        bad = ~np.isfinite(ub)
        if bad.any():
            ub[bad] = _lipschitz(va, fa, sel[bad], grid_b)
        u[sel] = np.minimum(u[sel], ub)
        parts = int(cuts.sum())
    return u, int(sel.size), parts, floor


def _retry(u, ok, va, fa, base, vb, fb, gb, margin, patch, cover) -> None:
    """A second try at coverage, in place, for the faces not covered: with the patch one
    ring wider across their edges (:func:`ring_groups`; base: the group of each vertex of A)."""
    sel = np.flatnonzero(~ok)
    if sel.size:
        u2, ok2 = cover(va, fa[sel], ring_groups(fa, base, sel), vb, fb, gb, margin=margin, patch=patch)
        u[sel], ok[sel] = u2, ok2


def _both(v, f, vs, fs, vmap, floor, eps, grid_raw, np_twin: bool) -> Bounds:
    v, f, vs, fs, vmap, slack = _prepare(v, f, vs, fs, vmap)
    f_ab, f_ba = (max(float(x), 0.0) for x in floor)
    eps = float(eps)
    if not (eps > 0.0 and np.isfinite(eps) and np.isfinite(f_ab) and np.isfinite(f_ba)):
        raise ValueError(f"hausdorff_bounds: eps > 0 and floors finite; got {eps}, {floor}")
    cb, cv = (cover_bounds_np, convex_bounds_np) if np_twin else (cover_bounds, convex_bounds)
    ids = np.arange(vs.shape[0], dtype=np.int64)
    # raw -> simplified: each raw face against the simplified faces around the vertices its
    # corners were collapsed into
    pa = patch_faces(fs, ids, vs.shape[0])
    u_ab, ok_ab = cb(v, f, vmap[f], vs, fs, ids, margin=slack, patch=pa)
    _retry(u_ab, ok_ab, v, f, vmap, vs, fs, ids, slack, pa, cb)
    need = ~ok_ab | (u_ab > f_ab + eps)
    gs = TriangleGrid(vs, fs) if need.any() else None
    u_ab, n_ab, p_ab, L_ab = _settle(u_ab, need, v, f, gs, f_ab, eps, cv)
    # simplified -> raw: each simplified face against the raw faces collapsed into its corners
    pb = patch_faces(f, vmap, vs.shape[0])
    u_ba, ok = cb(vs, fs, fs, v, f, vmap, margin=slack, patch=pb)
    _retry(u_ba, ok, vs, fs, ids, v, f, vmap, slack, pb, cb)
    need = ~ok | (u_ba > f_ba + eps)
    gr = grid_raw if grid_raw is not None else (TriangleGrid(v, f) if need.any() else None)
    u_ba, n_ba, p_ba, L_ba = _settle(u_ba, need, vs, fs, gr, f_ba, eps, cv)
    return Bounds(float(u_ab.max(initial=0.0)) + slack, float(u_ba.max(initial=0.0)) + slack, slack, u_ab, u_ba,
                  int(ok_ab.sum()), int(ok.sum()), n_ab, n_ba, p_ab + p_ba, (L_ab, L_ba))


def hausdorff_bounds(v: np.ndarray, f: np.ndarray, vs: np.ndarray, fs: np.ndarray, *, vmap: np.ndarray | None = None,
                     floor: tuple[float, float] = (0.0, 0.0), eps: float, grid_raw: TriangleGrid | None = None
                     ) -> Bounds:
    """Certified upper bounds of both one-sided Hausdorff distances between the raw mesh
    (v (V, 3), f (F, 3); a hole or flipped face sends the faces near it to the fallback,
    which needs no closure) and its simplification (vs (V', 3),
    fs (F', 3)), units of the vertices (module docstring). vmap (V,): the simplified vertex
    each raw vertex was collapsed into (default: the nearest one); floor: (raw ->
    simplified, back) distances already known at sample points (the stop rule: a face whose
    first bound is over floor + eps is bounded again by cutting, so each result is within
    about eps of max(floor, the true maximum) unless cutting ran out); eps > 0; grid_raw:
    the raw mesh's TriangleGrid when built. Numpy twin: :func:`hausdorff_bounds_np`."""
    return _both(v, f, vs, fs, vmap, floor, eps, grid_raw, False)


def hausdorff_bounds_np(v, f, vs, fs, *, vmap=None, floor=(0.0, 0.0), eps: float, grid_raw=None) -> Bounds:
    """numpy twin of :func:`hausdorff_bounds` (the same steps through the numpy twins; small meshes)."""
    return _both(v, f, vs, fs, vmap, floor, eps, grid_raw, True)
