"""A mesh's measured distance to the converged surface: the boundary of the set at the scene's
iterations, {x : |q_n| <= bailout for every n <= N} with q_0 the slice point of x and
q <- q^2 + c.

Both ways, in mm at the print size:

* surface to mesh: points ON the boundary found by rays from many directions (a Fibonacci
  sphere of directions, each ray aimed at a random point of the inner half of the bounding
  ball), walked in steps of half the numpy DE (:func:`qjulia.fractal.reference.orbit`), at
  least a sixteenth of a voxel, to the first point inside the set (its own escape test) and
  bisected between the last outside and the first inside one (to 1e-12 scene units); the exact distance of each to the mesh's triangles
  (:class:`qjulia.meshing.distance.TriangleGrid`). Its max is over the samples: a lower
  bound of the one-sided Hausdorff distance, which denser rays approach.
* mesh to surface: for every mesh vertex an upper bound of its distance to the boundary,
  the smallest of the distance to the nearest boundary point above and the distances along
  the vertex normal (and, where that finds none near, the six axis directions; either way, in steps of a quarter voxel up to a search range, then
  bisected) to a boundary crossing: each is the distance to a point of the boundary, so
  the max over the vertices bounds the one-sided Hausdorff distance from above (for the
  vertices; faces are within the vertices' bound plus their own sag).
"""
from __future__ import annotations

import math

import numpy as np

from ..scene import Julia

__all__ = ["inside", "boundary_points", "vertex_distances", "surface_errors"]


def inside(points: np.ndarray, julia: Julia, iterations: int) -> np.ndarray:
    """(M,) bool: the orbit of each scene point (M, 3) stays within the bailout for iterations
    steps (the set at that many iterations; its own loop, not the kernels')."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    origin, basis = julia.frame
    o, b = np.asarray(origin, np.float64), np.asarray(basis, np.float64)
    q = o[None, :] + p @ b                     # (M, 4)
    c = np.asarray(julia.c, np.float64)
    bail2 = float(julia.bailout) ** 2
    ok = np.einsum("ij,ij->i", q, q) <= bail2
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(int(iterations)):
            a = q[:, 0].copy()
            v = q[:, 1:]
            q = np.concatenate([(a * a - np.einsum("ij,ij->i", v, v))[:, None], 2.0 * a[:, None] * v], axis=1) + c
            ok &= np.einsum("ij,ij->i", q, q) <= bail2
            q[~ok] = 0.0
    return ok


def _de(points: np.ndarray, julia: Julia, iterations: int) -> np.ndarray:
    from ..fractal.reference import orbit
    origin, basis = julia.frame
    return orbit(points, julia.c, origin, basis, int(iterations), julia.bailout)[0]


def _bisect(a: np.ndarray, b: np.ndarray, julia: Julia, iterations: int, steps: int = 44) -> np.ndarray:
    """Points (M, 3) between a (outside) and b (inside) on the boundary, by bisection."""
    a, b = a.copy(), b.copy()
    for _ in range(steps):
        m = 0.5 * (a + b)
        ins = inside(m, julia, iterations)
        b[ins] = m[ins]
        a[~ins] = m[~ins]
    return 0.5 * (a + b)


def boundary_points(julia: Julia, iterations: int, radius: float, voxel: float, *, rays: int = 4000,
                    seed: int = 0, max_steps: int = 4000) -> np.ndarray:
    """(K, 3) float64 scene points on the boundary of the set at iterations, one per ray that
    meets it (see the module docs). radius: a ball (at the origin) holding the set; voxel: the
    walk's scale (scene units)."""
    rng = np.random.default_rng(seed)
    u = sphere_directions(rays)
    eye = 1.05 * radius * u
    g = rng.normal(size=(rays, 3))
    tgt = 0.5 * radius * g / np.linalg.norm(g, axis=1, keepdims=True) * rng.random((rays, 1)) ** (1 / 3)
    d = tgt - eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.zeros(rays)
    tmax = 2.2 * radius
    live = np.ones(rays, bool)
    floor = voxel / 16.0
    out = []
    for _ in range(max_steps):
        idx = np.flatnonzero(live)
        if idx.size == 0:
            break
        p = eye[idx] + t[idx, None] * d[idx]
        # the DE only speeds the walk up (it estimates the distance to the limit set, which the
        # set at N iterations holds): the inside test decides, and a step that lands inside is
        # bisected back to the boundary
        step = np.maximum(0.5 * _de(p, julia, iterations), floor)
        t[idx] += step
        q = eye[idx] + t[idx, None] * d[idx]
        ins = inside(q, julia, iterations)
        if ins.any():
            out.append(_bisect(p[ins], q[ins], julia, iterations))
        live[idx[ins]] = False
        live[idx[~ins][t[idx[~ins]] > tmax]] = False
    return np.concatenate(out) if out else np.zeros((0, 3))


def _crossed(best, j, a, b, v, ins0, julia, iterations, found) -> None:
    """A walk from vertices j (M,) crossed the boundary between a and b (M, 3), a on the
    vertex's side: bisect to the boundary point, lower best[j] to its distance from the
    vertex (in place; a vertex may appear more than once) and append the points to found
    (a list, or None)."""
    a_out = ~ins0[j]   # a on the outside when the vertex is outside
    pt = _bisect(np.where(a_out[:, None], a, b), np.where(a_out[:, None], b, a), julia, iterations)
    np.minimum.at(best, j, np.linalg.norm(pt - v[j], axis=1))
    if found is not None:
        found.append(pt)


def vertex_distances(v: np.ndarray, normals: np.ndarray, julia: Julia, iterations: int, *, reach: float,
                     step: float, surface: np.ndarray | None = None, refine_above=None,
                     directions: int = 48, fine_voxel: float | None = None, found: list | None = None,
                     counts: dict | None = None) -> np.ndarray:
    """(V,) upper bounds (scene units) of each vertex's distance to the boundary (module docs):
    along +-normals (V, 3) in steps up to reach, bisected (and along the six axis directions
    where that found none within reach / 2); and to the nearest of the boundary points
    surface (K, 3) when given; inf where none finds one. refine_above (scene units; or a
    function of the (V,) float64 bounds so far giving it): the vertices whose bound is over
    it are searched again along directions directions of a sphere (:func:`_refine`), which
    tightens the bound in crevices where the normal misses the nearest boundary; then, with
    fine_voxel (scene units) given, the worst of them finer (:func:`_refine_worst`). found: a
    list that gets the (M, 3) boundary points the walks met. counts: a dict that gets
    "refined" and "refined_fine", how many vertices each search took."""
    v = np.asarray(v, np.float64)
    n = np.asarray(normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    ins0 = inside(v, julia, iterations)
    best = np.full(len(v), np.inf)
    for sgn in (1.0, -1.0):
        pend = np.arange(len(v))
        prev = v.copy()
        k = 0
        while pend.size and k * step < reach:
            k += 1
            cur = v[pend] + sgn * k * step * n[pend]
            ins = inside(cur, julia, iterations)
            cross = ins != ins0[pend]
            if cross.any():
                j = pend[cross]
                _crossed(best, j, prev[j], cur[cross], v, ins0, julia, iterations, found)
            prev[pend] = cur
            pend = pend[~cross]
    # where the normal found nothing near, the six axis directions (each crossing is the
    # distance to a point of the boundary: still an upper bound)
    far = np.flatnonzero(best > 0.5 * reach)
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        if far.size == 0:
            break
        pend = far.copy()
        prev = v[pend].copy()
        k = 0
        while pend.size and k * step < reach:
            k += 1
            cur = v[pend] + k * step * axis
            ins = inside(cur, julia, iterations)
            cross = ins != ins0[pend]
            if cross.any():
                _crossed(best, pend[cross], prev[cross], cur[cross], v, ins0, julia, iterations, found)
            prev = cur[~cross]
            pend = pend[~cross]
    if surface is not None and len(surface):
        from scipy.spatial import cKDTree
        dd, _ = cKDTree(surface).query(v)
        best = np.minimum(best, dd)
    if refine_above is not None:
        above = float(refine_above(best) if callable(refine_above) else refine_above)
        best, n_ref = _refine(v, ins0, best, julia, iterations, step, above, directions, found)
        n_fine = 0
        if fine_voxel is not None:
            best, n_fine = _refine_worst(v, ins0, best, julia, iterations, fine_voxel, above, found)
        if counts is not None:
            counts.update(refined=n_ref, refined_fine=n_fine)
    return best


def sphere_directions(k: int) -> np.ndarray:
    """(k, 3) float64 unit vectors on a Fibonacci sphere (even coverage of all directions)."""
    i = np.arange(k) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / k)
    th = math.pi * (1.0 + 5 ** 0.5) * i
    return np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)


def _refine(v, ins0, best, julia, iterations, step, above, k, found=None, chunk=4096, todo=None):
    """Tighter upper bounds for the vertices whose bound is over above (scene units): from
    each, k directions of a Fibonacci sphere walked in steps of step up to its current bound,
    the first crossing of each bisected (each is a point of the boundary, so the nearest is
    still an upper bound; for a locally flat boundary at distance d the best of 48 directions
    lies within 0.3 rad of its normal, a bound within 5 % of d). Returns (the (V,) bounds,
    how many vertices were searched); todo: those vertices instead of the ones over above."""
    best = best.copy()
    u = sphere_directions(int(k))
    todo = np.flatnonzero(best > above) if todo is None else np.asarray(todo)
    chunk = max(1, chunk * 48 // len(u))
    for c0 in range(0, todo.size, chunk):
        j = todo[c0:c0 + chunk]
        vi = np.repeat(j, len(u))                     # (pairs,) vertex of each (vertex, direction)
        di = np.tile(np.arange(len(u)), j.size)
        prev = v[vi].copy()
        kk = 0
        while vi.size:
            kk += 1
            lim = best[vi]
            keep = kk * step < lim                    # a crossing past the bound cannot improve it
            vi, di, prev = vi[keep], di[keep], prev[keep]
            if not vi.size:
                break
            cur = v[vi] + kk * step * u[di]
            ins = inside(cur, julia, iterations)
            cross = ins != ins0[vi]
            if cross.any():
                _crossed(best, vi[cross], prev[cross], cur[cross], v, ins0, julia, iterations, found)
            vi, di, prev = vi[~cross], di[~cross], cur[~cross]
    return best, int(todo.size)


#: surface_errors searches again, along many directions, the vertices whose bound is over this
#: share of the tolerance (else of the largest bound)
REFINE_SHARE = 0.5
#: then the worst vertices, FINE_BATCH at a time (at most FINE_ROUNDS batches), along
#: FINE_DIRECTIONS directions in steps of a sixteenth of a voxel, until the largest bound is a
#: vertex searched so: the 48 directions step past thin filaments (crane at 352: a bound of
#: 1.03 mm where a lattice of 0.006 mm finds the set 0.35 mm away)
FINE_DIRECTIONS = 768
FINE_BATCH = 64
FINE_ROUNDS = 8


def _refine_worst(v, ins0, best, julia, iterations, voxel, above, found):
    """The fine search of surface_errors (see FINE_DIRECTIONS): (bounds, vertices searched)."""
    done = np.zeros(len(v), bool)
    for _ in range(FINE_ROUNDS):
        order = np.argsort(-best)
        pick = order[~done[order]][:FINE_BATCH]
        pick = pick[best[pick] > above]
        top = best[done].max() if done.any() else -np.inf
        if pick.size == 0 or best[pick[0]] <= top:
            break
        best, _ = _refine(v, ins0, best, julia, iterations, voxel / 16, above, FINE_DIRECTIONS, found, todo=pick)
        done[pick] = True
    return best, int(done.sum())


def surface_errors(res, julia: Julia, *, rays: int = 20000, seed: int = 0, reach_mm: float | None = None,
                   tolerance_mm: float | None = None, directions: int = 48) -> dict:
    """The mesh's (a qjulia MeshResult) distances to the converged surface at its iterations,
    in mm (module docs): surface_to_mesh_max_mm / _p99_mm over the boundary points (the
    rays' and those the vertex walks met; surface_points: how many, ray_points: the rays'), mesh_to_surface_max_mm / _p99_mm (upper bounds) over the
    vertices, max_mm the larger max. reach_mm: how far along each vertex normal a crossing is
    looked for (default 4 voxels; a budget passes 2.5 times its tolerance). The vertices whose
    bound is over REFINE_SHARE of tolerance_mm (else of the largest bound; refined: how many)
    are searched again along directions directions (:func:`vertex_distances`' refine_above);
    surface: what the figures are against (the set's boundary at the mesh's iterations)."""
    from ..meshing.distance import TriangleGrid
    it = int(res.stats["iterations"])
    mm = float(res.stats["scale_mm_per_unit"])
    v = res.to_scene(res.vertices)
    f = np.asarray(res.faces, np.int64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    radius = float(np.max(np.linalg.norm(v, axis=1))) * 1.1
    voxel = float(np.max(hi - lo)) / max(int(res.stats.get("resolution", 128)), 16)
    pts = boundary_points(julia, it, radius, voxel, rays=rays, seed=seed)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    reach = 4 * voxel if reach_mm is None else max(4 * voxel, reach_mm / mm)
    found = [pts]
    above = (lambda b: REFINE_SHARE * float(b.max())) if tolerance_mm is None else REFINE_SHARE * tolerance_mm / mm
    counts: dict = {}
    d_ms = vertex_distances(v, vn, julia, it, reach=reach, step=voxel / 4, surface=pts, refine_above=above,
                            directions=directions, fine_voxel=voxel, found=found, counts=counts) * mm
    # every boundary point met is a sample of the surface: the rays' and the vertex walks'
    pts = np.concatenate(found)
    d_sm = TriangleGrid(v, f).distances(pts) * mm if len(pts) else np.zeros(0)
    out = {"surface_points": int(len(pts)), "ray_points": int(len(found[0])), "vertices": int(len(v)),
           "surface_to_mesh_max_mm": float(d_sm.max()) if d_sm.size else math.nan,
           "surface_to_mesh_p99_mm": float(np.percentile(d_sm, 99)) if d_sm.size else math.nan,
           "mesh_to_surface_max_mm": float(d_ms.max()), "mesh_to_surface_p99_mm": float(np.percentile(d_ms, 99)),
           "iterations": it, "reach_mm": reach * mm, "refined": counts["refined"], "refined_fine": counts["refined_fine"],
           "surface": f"the set's boundary at {it} iterations (escape test)"}
    out["max_mm"] = max(out["surface_to_mesh_max_mm"], out["mesh_to_surface_max_mm"])
    return out
