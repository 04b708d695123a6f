"""Print preparation: local wall thickness (the report and the thin core), thickening only
where thin, the flat base cut, bed contact, hollowing with drain holes, thickness colours.

Meshes are (vertices (V, 3) float64, faces (F, 3) int), outward winding (positive
volume), z up; in millimetres with the print bed at z = 0 once scaled (the thickening
runs earlier, in scene units on the sampling grid).

**Wall thickness** at a vertex is the length of the chord along the inward vertex
normal to where the ray leaves the solid (:func:`wall_thickness`, Embree through
trimesh). Across a strand of radius r it is 2 r, across a plate of thickness d it is d,
with only a second-order error from the normal's direction (measured on marching-cubes
meshes of a torus tube 5 voxels across: 3 % low at the 1st percentile). A bump on a
thick body is as thick as the body under it: wall thickness is about walls and strands
that break or do not print, not about details smaller than the nozzle.

**The report** (:func:`thickness_survey`) measures exactly what can be thin and samples
the rest: the chord of every vertex, each cast stopped at a threshold T at or over the
printer limits and the 5th percentile (:func:`chord_lengths` through
:class:`qjulia.meshing.distance.ChordGrid`), so the minimum, the 1st and 5th percentiles and
the shares of area under 0.4 mm, 0.2 mm and the minimum thickness are the exact report's,
and the median from an area-weighted sample of full chords, within a DKW bound
(:func:`dkw_epsilon`) at a stated confidence.

**Thickening** (:func:`thin_core`, :func:`ball_field`): the thin core is the set of
chord midpoints of the vertices thinner than T (points of the medial axis of the thin
parts); the thickened solid is the union of the solid with balls of radius T / 2 around
them, taken as a smooth minimum of the two signed fields before marching cubes (half a
voxel wide, see qjulia.meshing.pipeline). A strand of
radius r < T / 2 becomes a tube of radius T / 2 along its axis, a thin plate a slab of
thickness T; every other surface point keeps its place.
"""
from __future__ import annotations


import numpy as np

from .arrays import bounds, extent, row_norms
from .repair import MeshError, build_manifold, face_geometry, vertex_components

__all__ = ["flat_base", "vertex_normals", "vertex_areas", "wall_thickness", "thickness_report", "thin_core",
           "chord_lengths", "thickness_survey", "dkw_epsilon",
           "ball_field", "blocks_near", "field_blocks", "plane_section", "bed_contact", "hollow", "thickness_colors",
           "THICKNESS_LIMITS_MM", "FIRST_LAYER_MM"]

#: printer limits the thickness report counts against: a 0.4 mm FDM nozzle, a resin printer
THICKNESS_LIMITS_MM = {"fdm_0.4": 0.4, "resin_0.2": 0.2}


def vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Unit outward vertex normals (V, 3) float64: the area-weighted sum of the incident
    faces' normals (zero for an unreferenced vertex)."""
    v = np.asarray(v, np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cr = np.cross(b - a, c - a)          # |cr| = twice the area: area weighting
    idx = f.ravel()
    n = np.stack([np.bincount(idx, weights=np.repeat(cr[:, k], 3), minlength=v.shape[0]) for k in range(3)], 1)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    np.divide(n, ln, out=n, where=ln > 0)
    return n


def vertex_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Surface area (V,) float64 that each vertex stands for: a third of each incident face."""
    area2, _ = face_geometry(np.asarray(v, np.float64), f)
    return np.bincount(f.ravel(), weights=np.repeat(area2 / 6.0, 3), minlength=v.shape[0])


def thickness_report(thickness: np.ndarray, areas: np.ndarray, *, limit: float | None = None) -> dict:
    """Summary of per-vertex thickness (mm) weighted by the surface area each vertex stands
    for: min_mm (the thinnest chord, one vertex's: where a convex edge, a crease or a hole's
    rim meets a face at an acute angle, a chord close to it is short whatever the wall)
    and min_at (its index in thickness), area-weighted 1st and 5th percentiles (1 % and
    5 % of the surface is thinner: the walls' figures), median, and the share of the
    surface area (0..1) thinner than each of THICKNESS_LIMITS_MM and than limit (when
    given).

    The percentiles walk the chords in sorted order (a stable sort, the area summed along
    it); only the chords under +inf are sorted (:func:`_sorted_below_inf`: a survey's
    chords are mostly inf, which sort after them in index order): the same figures as the
    full sort (:func:`thickness_report_sorted`, its twin)."""
    t = np.asarray(thickness, np.float64)
    w = np.asarray(areas, np.float64)
    total = float(w.sum())   # in index order: the same sum whatever the chords (a survey's and the full ones)
    part = _sorted_below_inf(t, w, total)
    if part is None:
        return thickness_report_sorted(t, w, limit=limit)
    order, ts, cw = part

    def pct(p):
        if total <= 0:
            return float("nan")
        i = int(np.searchsorted(cw, p / 100.0 * total))
        if i < ts.size:
            return float(ts[i])
        return float(ts[-1]) if ts.size == t.size else float("inf")   # past the chords under inf: inf

    return _report(t, w, total, float(ts[0]), int(order[0]), pct, limit)


def _sorted_below_inf(t, w, total):
    """(indices (K,) int64 of the chords t < +inf in stable sorted order, their chords (K,),
    the cumulative area (K,) along that order), the head of the full stable sort's walk;
    None where the head does not decide every figure as the full sort would: a NaN chord or
    a non-finite total (NaN sorts after inf), a negative area (the walk's sums not rising),
    no chord at all, or no chord under inf."""
    if t.size == 0 or not np.isfinite(total) or w.min() < 0:
        return None
    low = np.flatnonzero(t < np.inf)
    if low.size == 0 or (low.size < t.size and np.isnan(t).any()):
        return None
    order = low[np.argsort(t[low], kind="stable")]
    return order, t[order], np.cumsum(w[order])


def thickness_report_sorted(thickness: np.ndarray, areas: np.ndarray, *, limit: float | None = None) -> dict:
    """:func:`thickness_report` from the stable sort of every chord (its twin; and its path
    where a NaN chord or weight leaves the sorted head short of the answer)."""
    t = np.asarray(thickness, np.float64)
    w = np.asarray(areas, np.float64)
    order = np.argsort(t, kind="stable")
    ts, cw = t[order], np.cumsum(w[order])
    total = float(w.sum())   # (in index order, as thickness_report's)

    def pct(p):
        if total <= 0:
            return float("nan")
        return float(ts[min(int(np.searchsorted(cw, p / 100.0 * total)), ts.size - 1)])

    return _report(t, w, total, float(ts[0]) if ts.size else float("nan"), int(order[0]) if ts.size else None,
                   pct, limit)


def _report(t, w, total, tmin, at, pct, limit) -> dict:
    def below(x):
        return float(w[t < x].sum() / total) if total > 0 else 0.0

    out = {"min_mm": tmin, "min_at": at, "p1_mm": pct(1), "p5_mm": pct(5),
           "median_mm": pct(50), "below_mm": {k: below(x) for k, x in THICKNESS_LIMITS_MM.items()}}
    if limit is not None and limit > 0:
        out["limit_mm"] = float(limit)
        out["below_limit"] = below(limit)
    return out


def flat_base(v, f, cut: float):
    """Cut the solid with the plane z = min z + cut (manifold3d's trim by plane) and keep what
    is above: (vertices (V, 3) float64, faces (F, 3) int64), the cut face flat at that z."""
    z = float(np.asarray(v)[:, 2].min()) + float(cut)
    import manifold3d
    out = _manifold(v, f).trim_by_plane((0.0, 0.0, 1.0), z)
    if out.status() != manifold3d.Error.NoError or out.is_empty():
        raise MeshError("flat base: the cut left no valid solid")
    return _from_manifold(out)


#: a hit on a face the ray meets at under this cosine (the face's outward normal against
#: the ray's direction) grazes the face, it is no exit: the ray goes on from there (a
#: vertex on an edge between perpendicular faces, a drain hole's rim, can have its normal
#: in one face's plane, and its ray then runs along that face)
GRAZE_COS = 1e-3
#: the most grazing hits one chord goes past
GRAZE_TRIES = 4


def wall_thickness(v: np.ndarray, f: np.ndarray, n: np.ndarray | None = None, *,
                   at: np.ndarray | None = None) -> np.ndarray:
    """Local wall thickness (V,) float64 at each vertex (or (K,) at the vertices at), in the
    units of v: the length of the chord along the inward vertex normal, from the vertex to
    where the ray leaves the solid (the first surface hit that is not a graze, GRAZE_COS:
    the ray goes past at most GRAZE_TRIES of those; Embree's ray caster through embreex
    on float32 coordinates centred on the mesh; an internal void counts as outside; see
    the module docs). The ray starts 1e-5 of the extent inside, so it never hits the
    vertex's own faces. inf where the ray finds no exit (never on a closed mesh, but
    floating point can let a ray slip through an edge) or the normal is undefined.
    n: the vertex normals when known (:func:`vertex_normals`)."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as e:
        raise MeshError(f"wall thickness needs Embree ({e}); pip install embreex") from None
    v = np.asarray(v, np.float64)
    if n is None:
        n = vertex_normals(v, f)
    lo, hi = bounds(v)
    c = 0.5 * (lo + hi)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=scene, vertices=(v - c).astype(np.float32), indices=np.ascontiguousarray(f, np.int32))
    fa = v[f[:, 0]]
    fn = np.cross(v[f[:, 1]] - fa, v[f[:, 2]] - fa)
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    if at is not None:
        v, n = v[at], n[at]
    eps = 1e-5 * float(extent(v).max() or 1.0)
    org = v - c - eps * n
    hit = scene.run(org.astype(np.float32), np.ascontiguousarray(-n, np.float32), output=1)
    prim, t = hit["primID"].astype(np.int64), hit["tfar"].astype(np.float64)
    for _ in range(GRAZE_TRIES):   # t: from org to the hit
        hp = np.flatnonzero(prim >= 0)
        g = hp[-np.einsum("ij,ij->i", fn[prim[hp]], n[hp]) < GRAZE_COS]
        if g.size == 0:
            break
        h2 = scene.run((org[g] - (t[g] + eps)[:, None] * n[g]).astype(np.float32),
                       np.ascontiguousarray(-n[g], np.float32), output=1)
        prim[g] = h2["primID"]
        t[g] += eps + h2["tfar"].astype(np.float64)
    t = np.where(prim >= 0, t + eps, np.inf)
    t[np.linalg.norm(n, axis=1) == 0] = np.inf
    return t


def chord_lengths(v: np.ndarray, f: np.ndarray, n: np.ndarray | None = None, *, at: np.ndarray | None = None,
                  upto: float = np.inf, grid=None) -> np.ndarray:
    """The chords of :func:`wall_thickness` (K,) float64 (every vertex, or the vertices at),
    cast through :class:`qjulia.meshing.distance.ChordGrid` in float64 on v as it is: the
    same start 1e-5 of the extent (of the whole mesh) inside, the same grazing rule
    (GRAZE_COS, GRAZE_TRIES). Exact where shorter than upto; inf where the chord is upto
    or longer (the walk stops there: a cast costs what its first upto does), where the
    ray finds no exit or the normal is undefined. grid: the mesh's ChordGrid when built."""
    from .distance import ChordGrid
    v = np.asarray(v, np.float64)
    if n is None:
        n = vertex_normals(v, f)
    if grid is None:
        grid = ChordGrid(v, f)
    eps = 1e-5 * float(grid.extent.max() or 1.0)   # (the extent of v, measured once by the grid)
    if at is not None:
        at = np.asarray(at)
        if at.dtype == bool and at.shape != (v.shape[0],):
            raise ValueError(f"chord_lengths: a mask of shape {at.shape} for {v.shape[0]} vertices")
        at = np.flatnonzero(at) if at.dtype == bool else at.ravel()
    m = v.shape[0] if at is None else at.size
    t = np.empty(m)
    for a in range(0, m, CHORD_CHUNK):   # the rays' starts and directions a chunk at a time
        k = slice(a, a + CHORD_CHUNK) if at is None else at[a:a + CHORD_CHUNK]   # (every vertex: views)
        vk, nk = v[k], n[k]
        s = grid.exits(vk - eps * nk, -nk, smax=float(upto) - eps, graze_cos=GRAZE_COS, tries=GRAZE_TRIES, eps=eps)
        s += eps
        s[~(s < upto) | (row_norms(nk) == 0)] = np.inf
        t[a:a + s.size] = s
    return t


#: rays per :meth:`ChordGrid.exits` call in :func:`chord_lengths` (their starts and
#: directions, 48 bytes each, are made a chunk at a time, not for every vertex at once)
CHORD_CHUNK = 1 << 18
#: meshes with more vertices than this get the survey (:func:`thickness_survey`); smaller
#: ones every chord in full
SURVEY_ABOVE = 100_000
#: the area-weighted sample of full chords that the survey takes
SURVEY_SAMPLE = 20_000
#: the sampled figures hold together with probability at least 1 - SURVEY_ALPHA (DKW)
SURVEY_ALPHA = 1e-3
#: the percentile (%) the survey measures exactly, at every vertex, when it is under the cap
SURVEY_EXACT_PERCENT = 5.0
#: the cap: the survey's threshold goes no higher than this many times the largest printer
#: limit (THICKNESS_LIMITS_MM, limit): percentiles over it (a chunky print) are sampled
SURVEY_CAP = 8.0


def dkw_epsilon(m: int, alpha: float) -> float:
    """The Dvoretzky-Kiefer-Wolfowitz bound (Massart's constant): m independent draws from a
    distribution give an empirical CDF within this of the true one everywhere, with
    probability at least 1 - alpha: sqrt(ln(2 / alpha) / (2 m))."""
    return float(np.sqrt(np.log(2.0 / alpha) / (2.0 * m)))


def _sample_chords(v, f, n, idx, grid, need: int, longest: float) -> tuple[np.ndarray, int]:
    """(The sorted chords (K,) float64 mm of the draws idx (K,) int (vertex indices of the
    mesh v (V, 3) float64 mm, f (F, 3), normals n (V, 3), its ChordGrid grid; repeats
    allowed): exact for the need shortest, inf past them where longer than the walk went;
    the rays cast). Each distinct vertex is cast once, in index order (neighbours in
    memory), the walk stopped at 2 SURVEY_CAP times the largest of THICKNESS_LIMITS_MM;
    the ones that went that far are cast again at twice the length until need of the
    draws are measured (or the walk is longer than longest mm, which no chord of the mesh
    reaches): the quantiles up to need / K are those of the full chords (the others are
    at least as long, and sort after them)."""
    uniq, inv = np.unique(idx, return_inverse=True)
    upto = 2.0 * SURVEY_CAP * max(THICKNESS_LIMITS_MM.values())
    t = chord_lengths(v, f, n, at=uniq, upto=upto, grid=grid)
    rays = int(uniq.size)
    while np.isfinite(t[inv]).sum() < need and upto < longest:
        upto *= 2.0
        rest = np.flatnonzero(~np.isfinite(t))
        t[rest] = chord_lengths(v, f, n, at=uniq[rest], upto=upto, grid=grid)
        rays += int(rest.size)
    return np.sort(t[inv]), rays


def thickness_survey(v: np.ndarray, f: np.ndarray, *, limit: float | None = None, exact: bool = False,
                     sample: int = SURVEY_SAMPLE, alpha: float = SURVEY_ALPHA, seed: int = 0,
                     above: int = SURVEY_ABOVE, threshold_mm: float | None = None) -> tuple[dict, np.ndarray]:
    """The wall-thickness report (:func:`thickness_report`) of the mesh v (V, 3) float64 mm,
    f (F, 3) int outward, at the cost of its thin parts: (report, thickness (V,) float64
    mm: the chord of every vertex measured in full, inf for the ones found at least
    report["exact_below_mm"]).

    Method ("survey", for more than above vertices unless exact): (1) the chords
    (:func:`chord_lengths`) at sample vertices drawn with replacement with probability in
    proportion to their area (:func:`vertex_areas`), so their empirical CDF estimates the
    report's area-weighted one: by the DKW inequality within eps = :func:`dkw_epsilon`
    (sample, alpha) everywhere with probability 1 - alpha (eps 0.014 for 20 000 and 1e-3);
    each measured up to where the sample is read (its quantile at 50 % + eps, the top of
    the median's range; :func:`_sample_chords`), the longer ones only known to be longer.
    (2) A threshold T: the largest of the printer limits L (THICKNESS_LIMITS_MM and limit)
    and the sample's upper bound of the SURVEY_EXACT_PERCENT percentile (its quantile at
    5 % + eps), at most SURVEY_CAP L. (3) The chord of EVERY vertex, the walk stopped at T
    (a cast costs what its first T does): exact below T, so no thin part can be missed,
    however small; where the report's 5th percentile is not among them (the sample's bound
    failed, probability <= alpha) T doubles, up to the cap, and the rest are cast again,
    and so it does past the cap until the thinnest chord is among them (a chunky print).
    So min_mm, min_at, below_mm and below_limit are always the exact report's, and p1_mm,
    p5_mm, median_mm are wherever they lie under T (as a rule p1 and p5 are): the same
    numbers from the same chords (thickness_report on all V chords, those of T or more
    counted as inf, which sorts and sums them alike). A percentile p past the chords under
    T (the median, as a rule; p1 and p5 of a print whose thin 5 % is thicker than the cap)
    is the sample's quantile (at least T), inside range_mm[its key] (the sample's quantiles
    at p -+ eps) with probability 1 - alpha, all three at once.

    The report adds method ("survey" or "exact"), exact_below_mm (T; None when exact),
    exact_share (the area share measured exactly, chords under T), sample (draws), cdf_error
    (eps), confidence (1 - alpha), range_mm ({"p1_mm", "p5_mm", "median_mm": [lo, hi]},
    lo == hi where measured), sample_min_mm (the sample's thinnest chord: what a sample
    alone would have called the minimum) and rays (chords cast, the re-casts included).
    "exact" (every chord in full) has sample 0, cdf_error 0, confidence 1. threshold_mm:
    start T there instead (at least the limits; tests)."""
    from .distance import ChordGrid, vertex_frames
    v = np.asarray(v, np.float64)
    nv = v.shape[0]
    n, a = vertex_frames(v, f)
    grid = ChordGrid(v, f)
    keys = {"p1_mm": 0.01, "p5_mm": 0.05, "median_mm": 0.5}
    if exact or nv <= max(int(above), 0) or sample <= 0:
        t = chord_lengths(v, f, n, grid=grid)
        rep = thickness_report(t, a, limit=limit)
        rep.update(method="exact", exact_below_mm=None, exact_share=1.0, sample=0, cdf_error=0.0, confidence=1.0,
                   range_mm={k: [rep[k], rep[k]] for k in keys}, sample_min_mm=rep["min_mm"], rays=int(nv))
        return rep, t
    total = float(a.sum())
    rng = np.random.default_rng(seed)
    idx = rng.choice(nv, size=int(sample), p=a / total)
    eps = dkw_epsilon(int(sample), alpha)
    longest = 2.0 * float(np.linalg.norm(grid.extent)) + 1.0
    ts, rays = _sample_chords(v, f, n, idx, grid, int(np.ceil((0.5 + eps) * idx.size)), longest)

    def quantile(p):   # the sample's: the smallest chord with empirical CDF >= p
        return float(ts[min(max(int(np.ceil(p * ts.size)) - 1, 0), ts.size - 1)])
    floor_mm = max([*THICKNESS_LIMITS_MM.values(), float(limit) if limit else 0.0])
    cap = SURVEY_CAP * floor_mm
    if threshold_mm is None:
        upto = min(max(floor_mm, quantile(SURVEY_EXACT_PERCENT / 100.0 + eps) * (1.0 + 1e-9)), cap)
    else:
        upto = max(floor_mm, float(threshold_mm))
    t = chord_lengths(v, f, n, upto=upto, grid=grid)
    rays += nv
    rep = thickness_report(t, a, limit=limit)
    while True:   # the thinnest chord measured, and the 5th percentile up to the cap (the report's sums decide)
        need_min = not rep["min_mm"] < upto and upto < longest
        if not (need_min or (not rep["p5_mm"] < upto and upto < cap)):
            break
        upto = 2.0 * upto if need_min else min(2.0 * upto, cap)
        rest = np.flatnonzero(~np.isfinite(t))
        t[rest] = chord_lengths(v, f, n, at=rest, upto=upto, grid=grid)
        rays += int(rest.size)
        rep = thickness_report(t, a, limit=limit)
    ranges = {}
    for k, p in keys.items():
        if rep[k] < upto:                 # measured: exact
            ranges[k] = [rep[k], rep[k]]
        else:                             # among the chords of T or more: the sample's
            rep[k] = max(quantile(p), upto)
            ranges[k] = [max(quantile(p - eps), upto), max(quantile(p + eps), upto)]
    rep.update(method="survey", exact_below_mm=float(upto), exact_share=float(a[t < upto].sum() / total),
               sample=int(sample), cdf_error=eps, confidence=1.0 - float(alpha), range_mm=ranges,
               sample_min_mm=float(ts[0]), rays=rays)
    return rep, t


# ----------------------------------------------------------------------------
# thickening only where thin (scene units, on the sampling grid)

def thin_core(v: np.ndarray, n: np.ndarray, thickness: np.ndarray, limit: float) -> np.ndarray:
    """Chord midpoints (K, 3) float64 of the vertices thinner than limit: v - thickness / 2 * n
    (the thin parts' medial axis, sampled), for finite thickness < limit."""
    sel = np.isfinite(thickness) & (thickness < limit)
    return np.asarray(v, np.float64)[sel] - 0.5 * thickness[sel, None] * n[sel]


def ball_field(points: np.ndarray, core: np.ndarray, radius: float, *, reach: float) -> np.ndarray:
    """Signed distance (M,) float64 of points (M, 3) to the union of the balls of radius
    radius around core (K, 3): |p - nearest core point| - radius, negative inside; +inf
    where no core point is within reach (a cKDTree query bounded by reach)."""
    from scipy.spatial import cKDTree
    if core.shape[0] == 0 or points.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    d, _ = cKDTree(core).query(points, distance_upper_bound=float(reach), workers=-1)
    return d - float(radius)


def blocks_near(core: np.ndarray, reach: float, lo: np.ndarray, h: float, bs: int, n: int) -> np.ndarray:
    """Sub-blocks (edge bs / 2 cells) of the grid (samples lo + i h, n cells per side) whose
    cubes come within reach of a core point: (S, 3) int64 sub-block indices, sorted, unique."""
    sb = bs // 2
    ns = -(-n // bs) * 2
    if core.shape[0] == 0:
        return np.zeros((0, 3), np.int64)
    a = np.floor((core - reach - lo) / h).astype(np.int64)          # first cube index touched
    b = np.ceil((core + reach - lo) / h).astype(np.int64) - 1        # last cube index touched
    a = np.clip(a, 0, n - 1) // sb
    b = np.clip(b, 0, n - 1) // sb
    span = int((b - a).max()) + 1
    out = []
    for dx in range(span):
        for dy in range(span):
            for dz in range(span):
                d = np.array([dx, dy, dz])
                ok = np.all(a + d <= b, axis=1)
                out.append(a[ok] + d)
    sub = np.concatenate(out)
    sub = sub[np.all(sub < ns, axis=1)]
    return np.unique(sub, axis=0)


def field_blocks(origins: np.ndarray, m: int, lo: np.ndarray, h: float, n: int, P: np.ndarray, level: float,
                 nudge: float, *, chunk: int = 2048) -> np.ndarray:
    """The sampler's signed field at every sample of blocks (K, m, m, m) float32 with first
    sample indices origins (K, 3): DE - level from :func:`qjulia.march.tracer.point_values`
    (a non-finite DE is inside, -level), values within nudge of 0 pushed to +-nudge, the
    outer grid layer (index 0 or n) forced outside (+h), as in the sampling kernels."""
    from ..march.tracer import point_values
    k = origins.shape[0]
    out = np.empty((k, m, m, m), np.float32)
    ar = np.arange(m)
    loc = np.stack(np.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3)
    for a in range(0, k, chunk):
        idx = origins[a:a + chunk, None, :] + loc[None]                   # (c, m^3, 3) global indices
        de, _, _ = point_values((lo + idx * h).reshape(-1, 3), P)
        val = np.where(np.isfinite(de), de, 0.0) - level
        small = np.abs(val) < nudge
        val[small] = np.where(val[small] < 0.0, -nudge, nudge)
        edge = np.any((idx <= 0) | (idx >= n), axis=2).ravel()
        val[edge] = h
        out[a:a + chunk] = val.reshape(-1, m, m, m)
    return out


# ----------------------------------------------------------------------------
# bed contact, hollowing, colours (millimetres)

#: the first layer's height; the bed contact is the cross-section at its middle (where a
#: slicer samples the layer)
FIRST_LAYER_MM = 0.2


def _manifold(v, f):
    """The manifold3d.Manifold of (v, f); MeshError naming manifold3d's status if it refuses."""
    m, st = build_manifold(v, f)
    if m is None:
        raise MeshError(f"manifold3d rejected the mesh: {st.name}")
    return m


def _from_manifold(m) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int64) of a manifold3d result. Booleans leave a
    few zero-area triangles that the validity predicate rejects: manifold3d's simplify at
    1e-8 of the extent removes most without moving the surface; the rest are needles
    between two vertices at the same float32 position, which are welded (the triangle
    then has a repeated corner and is dropped, its neighbours meet directly)."""
    bb = m.bounding_box()
    ext = max(float(bb[3] - bb[0]), float(bb[4] - bb[1]), float(bb[5] - bb[2]), 1e-30)
    mm = m.simplify(1e-8 * ext).to_mesh()
    v = np.asarray(mm.vert_properties[:, :3], np.float32)
    f = np.asarray(mm.tri_verts, np.int64)
    u, first, inv = np.unique(v, axis=0, return_index=True, return_inverse=True)
    if u.shape[0] < v.shape[0]:
        order = np.argsort(first, kind="stable")        # keep manifold3d's vertex order
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        v, f = u[order], rank[inv.ravel()][f]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    v = v.astype(np.float64)
    return v, _flip_flat(v, f)


def _flip_flat(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Remove zero-area triangles whose corner lies on the opposite edge (three collinear
    points) by flipping that longest edge with the neighbour across it: (a, b, c) and
    (b, a, d) become (c, a, d) and (c, d, b), the same surface without the sliver. f is
    changed in place and returned; a triangle whose flip would be flat too stays (the
    validity predicate then rejects the mesh)."""
    area2, _ = face_geometry(v, f)
    for i in np.flatnonzero(area2 == 0).tolist():
        tri = f[i].tolist()
        k = int(np.argmax([np.linalg.norm(v[tri[(k + 1) % 3]] - v[tri[k]]) for k in range(3)]))
        a, b, c = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
        across = np.flatnonzero(((f == b) & (np.roll(f, -1, axis=1) == a)).any(axis=1))
        if across.size != 1:
            continue
        j = int(across[0])
        d = next(x for x in f[j].tolist() if x not in (a, b))
        new = np.array([[c, a, d], [c, d, b]], f.dtype)
        if (face_geometry(v, new)[0] > 0).all():
            f[i], f[j] = new
    return f


def plane_section(v: np.ndarray, f: np.ndarray, z: float) -> tuple[float, int]:
    """The cross-section of a closed, consistently wound mesh (v (V, 3), f (F, 3)) by the
    plane Z = z, from the arrays in one pass: (area in the square of v's units, islands,
    the regions of material: outer contours, and contours inside holes, each counted once,
    as manifold3d's CrossSection.decompose does).

    A vertex with Z >= z counts as above. Each face with corners on both sides gives one
    segment, from its edge that goes up (in winding order) to the one that goes down;
    consistent winding chains them into closed contours, oriented one way around material
    and the other around holes, so the shoelace sum over all segments is the net area (up to
    its sign, the sense of the outer contours). Contours are the connected components of
    the crossing edges (each segment joins two); an island is a contour whose signed area
    has the outer contours' sign."""
    v = np.asarray(v, np.float64)
    f = np.asarray(f)
    above = v[:, 2] >= z
    a = above[f]
    keep = (a[:, 0] != a[:, 1]) | (a[:, 1] != a[:, 2])   # corners on both sides (column-wise, not a row sum)
    if not keep.any():
        return 0.0, 0
    fc, ac = f[keep], a[keep]
    nxt = np.roll(ac, -1, axis=1)
    rows = np.arange(fc.shape[0])
    ends = []
    for j in (np.argmax(~ac & nxt, axis=1), np.argmax(ac & ~nxt, axis=1)):   # the up edge, the down edge
        s, d = fc[rows, j], fc[rows, (j + 1) % 3]
        lo, hi = np.minimum(s, d), np.maximum(s, d)     # each edge computed once for both its faces
        t = (z - v[lo, 2]) / (v[hi, 2] - v[lo, 2])
        ends.append((v[lo, :2] + t[:, None] * (v[hi, :2] - v[lo, :2]), lo.astype(np.int64) * v.shape[0] + hi))
    (p, kp), (q, kq) = ends
    seg = 0.5 * (p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1])
    total = float(seg.sum())
    keys, inv = np.unique(np.concatenate([kp, kq]), return_inverse=True)
    inv = inv.astype(np.int32)
    # each segment joins its two edges: the components of that graph (the mesh's union-find, a
    # segment as the face (a, b, b); no scipy.sparse, whose import costs more than the section)
    seg_faces = np.stack([inv[:rows.size], inv[rows.size:], inv[rows.size:]], 1)
    lab = vertex_components(np.empty((keys.size, 0)), seg_faces)[inv[:rows.size]]
    loops = np.bincount(lab, weights=seg)
    return abs(total), int((loops * np.sign(total) > 0).sum())


def bed_contact(v: np.ndarray, f: np.ndarray, *, layer: float = FIRST_LAYER_MM) -> dict:
    """The print's footprint on the bed (mesh in mm, bed at z = min z): area_mm2, the area of
    the cross-section at half the first layer's height (:func:`plane_section`), islands,
    the separate contact regions, at_z_mm, and footprint_mm2, the xy bounding-box area of
    the whole print."""
    v = np.asarray(v)
    lo, hi = bounds(v)
    area, islands = plane_section(v, f, float(lo[2]) + 0.5 * layer)
    return {"area_mm2": area, "islands": islands, "at_z_mm": 0.5 * layer,
            "footprint_mm2": float((hi[0] - lo[0]) * (hi[1] - lo[1]))}


def thickness_colors(thickness: np.ndarray, limit: float) -> np.ndarray:
    """RGBA uint8 (V, 4): thinner than limit red (darker the thinner), limit to 1.5 limit
    through orange to yellow, thicker fading to a light grey by 3 limit."""
    x = np.nan_to_num(np.asarray(thickness, np.float64) / float(limit), nan=0.0, posinf=10.0)
    stops = np.array([0.0, 0.999, 1.0, 1.5, 3.0])
    rgb = np.array([[110, 0, 0], [230, 20, 20], [255, 140, 0], [250, 220, 40], [215, 215, 210]], np.float64)
    out = np.empty((x.shape[0], 4), np.uint8)
    for k in range(3):
        out[:, k] = np.rint(np.interp(x, stops, rgb[:, k])).astype(np.uint8)
    out[:, 3] = 255
    return out


def _surface_points(v: np.ndarray, f: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle at most spacing apart (a barycentric grid of k = ceil(longest
    edge / spacing) steps per triangle), (N, 3) float64."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    le = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                          np.linalg.norm(a - c, axis=1)]), axis=0)
    k = np.maximum(1, np.ceil(le / spacing)).astype(np.int64)
    out = []
    for kk in np.unique(k):
        sel = k == kk
        i, j = np.meshgrid(np.arange(kk + 1), np.arange(kk + 1), indexing="ij")
        ok = i + j <= kk
        u, w = (i[ok] / kk)[:, None, None], (j[ok] / kk)[:, None, None]
        out.append((a[sel] + u * (b[sel] - a[sel]) + w * (c[sel] - a[sel])).reshape(-1, 3))
    return np.concatenate(out)


#: tries of the hollow's cavity level (each measured; a too thin wall moves the cavity in)
HOLLOW_TRIES = 4
#: a drain hole comes out of the solid through a bottom tilted at most this much (degrees
#: from the horizontal): its rim is a wedge of at least 90 - this between the hole and the
#: outer surface, not a sliver along a side
DRAIN_EXIT_TILT_DEG = 60.0
#: the voxelisation's distance (the EDT between voxel centres) is within sqrt(3) voxels of
#: the exact distance to the surface; the exact distance is taken where the EDT is within
#: this many voxels of a level, so that every grid edge marching cubes crosses has the exact
#: field at both ends (1-Lipschitz: the ends of a crossing edge are within a voxel of it)
EXACT_BAND_VOX = 3.0


def _distance_field(v, f, p: float):
    """A lazily exact distance to the surface of the closed mesh (v, f) (mm) inside it, on
    voxels of edge p: (origin (3,) mm of voxel (0, 0, 0)'s corner, field(*levels) -> (nx,
    ny, nz) float32 mm at the voxel centres, 0 outside, air (nx, ny, nz) bool: the voxels
    outside that hold no surface point).

    Voxels of edge p hold the surface points of :func:`_surface_points` (they count as
    outside); inside are the voxels enclosed by them (scipy.ndimage's hole filling); edt
    is their Euclidean distance transform (to the nearest surface voxel's centre).
    field(*levels) is the exact distance from each voxel centre to the surface
    (:func:`qjulia.meshing.repair.point_distances`) wherever the edt is within
    EXACT_BAND_VOX voxels of one of the levels, the edt elsewhere (computed once per voxel
    and kept): smooth where marching cubes cuts it, so the cavity's faces follow the outer
    surface instead of the voxels' staircase (whose coplanar facets strict checkers
    misjudge) and the wall comes out at the level, not up to a voxel under it."""
    from scipy import ndimage

    from .repair import point_distances
    lo, hi = v.min(axis=0), v.max(axis=0)
    origin = lo - 1.5 * p
    shape = tuple(int(x) for x in np.ceil((hi - lo) / p).astype(np.int64) + 4)
    pts = _surface_points(v, f, 0.5 * p)
    idx = np.floor((pts - origin) / p).astype(np.int64)
    shell = np.zeros(shape, bool)
    shell[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    inside = ndimage.binary_fill_holes(shell) & ~shell
    edt = (ndimage.distance_transform_edt(inside) * p).astype(np.float32)
    exact = np.full(shape, np.nan, np.float32)

    def field(*levels: float) -> np.ndarray:
        near = np.zeros(shape, bool)
        for level in levels:
            near |= np.abs(edt - level) < EXACT_BAND_VOX * p
        need = inside & np.isnan(exact) & near
        k = np.argwhere(need)
        if k.shape[0]:
            exact[need] = point_distances(origin + (k + 0.5) * p, v, f)
        return np.where(np.isnan(exact), edt, exact)
    air = ~inside & ~shell
    return origin, field, air


def _cavities(dist: np.ndarray, level: float, origin: np.ndarray, p: float, lim: float):
    """Cavity solids {dist > level} of the distance grid (voxel centres origin + (i + 1/2) p;
    values within NUDGE p of the level pushed off it):
    (manifold3d solids of at least lim mm^3, their vertices (N_k, 3) each, all cavity
    vertices (N, 3))."""
    from .extract import mesh_dense
    from .repair import clean, face_components, face_geometry
    if not (dist > level).any():
        return [], [], np.zeros((0, 3))
    from .sampling import NUDGE
    val = (level - dist).astype(np.float32)                          # negative in the cavity: outward faces
    small = np.abs(val) < NUDGE * p           # off the level, as the sampler does (degenerate faces otherwise)
    val[small] = np.where(val[small] < 0, -NUDGE * p, NUDGE * p)
    cvi, cfi = mesh_dense(val)
    c = clean(origin + (cvi + 0.5) * p, cfi, keep="all", min_faces=0)
    lab = face_components(c.vertices, c.faces)
    vol_c = np.bincount(lab, weights=face_geometry(c.vertices, c.faces)[1]) / 6.0
    cav, verts = [], []
    for k in np.flatnonzero(vol_c >= lim):
        fk = c.faces[lab == k]
        cav.append(_manifold(c.vertices, fk))
        verts.append(c.vertices[np.unique(fk.ravel())])
    return cav, verts, (np.concatenate(verts) if verts else np.zeros((0, 3)))


def _drill_reach(r: float, p: float) -> float:
    """The farthest corner of a drain drill's top (:func:`_drill_box`: half-side at most
    r + 0.15 p, the top p / 2 under its voxel centre) from that voxel centre, mm."""
    return float(np.sqrt(2.0 * (r + 0.15 * p) ** 2 + (0.5 * p) ** 2))


def _drain_points(dist: np.ndarray, air: np.ndarray, level: float, origin: np.ndarray, p: float, r: float,
                  wall: float, cav_verts: list) -> list:
    """Where each cavity's drain holes go: per cavity (a list of (K_k, 3) vertex arrays), a
    list of at most two (top (3,) mm, bottom z mm); dist: the distance field (0 outside
    the solid), air: the voxels outside that hold no surface point.

    A top is a voxel centre (1) farther than level + reach + p / 10 from the outer surface
    by dist (exact there: :func:`_distance_field` with that level), reach
    (:func:`_drill_reach`) the farthest corner of the drill's top from it, so the ball of
    radius reach around it lies in the cavity (the distance is 1-Lipschitz): the drill
    ending there opens into the cavity with its whole top and eats into no wall; (2) under
    which the drill (half-side rr = r + 0.15 p at most) leaves the solid cleanly through a
    bottom tilted at most DRAIN_EXIT_TILT_DEG: going down its column, the square of
    half-side rr + wall around its axis first meets a voxel that is not inside at most
    wall tan(tilt) over the layer where the drill's own square first does (the exit), and
    the drill's square lies in air whole at most 2 rr tan(tilt) under the exit. So the
    drill keeps wall from the outer surface down to wall tan(tilt) over its exit, and its
    rim is a wedge of at least 90 - tilt degrees, not a sliver along a side. The drill
    ends a quarter voxel into that layer of air (the bottom z), so it cuts no part of the
    solid lower down. Each connected region of tops belongs to the cavity of the cavity
    vertex nearest to one of its points. The first hole is at a cavity's lowest top; the
    second (the air inlet) at the lowest top 3 drain widths (6 r) or more away in xy and
    in the lowest quarter of the cavity's height, when there is one. A cavity with no top
    (narrower than the drill everywhere, or over no clean way out) gets no hole."""
    from scipy import ndimage
    from scipy.spatial import cKDTree
    out = [[] for _ in cav_verts]
    rr = r + 0.15 * p                                      # the drill's half-side at most (_drill_box)
    deep = dist >= level + _drill_reach(r, p) + 0.1 * p
    if not deep.any() or not cav_verts:
        return out
    solid = dist > 0
    layer = np.arange(dist.shape[2], dtype=np.int32)

    def last(mask, half, full):
        """per voxel: the highest layer at or under it where the square of half-side half
        around the voxel's column holds a voxel of mask (full: only such voxels)"""
        a = 2 * int(np.ceil(half / p - 0.5)) + 1
        filt = ndimage.minimum_filter if full else ndimage.maximum_filter
        met = filt(mask, size=(a, a, 1), mode="constant", cval=True)
        return np.maximum.accumulate(np.where(met, layer, -1), axis=2)
    exit_ = last(~solid, rr, False)
    below = last(air, rr, True)
    steep = np.tan(np.radians(DRAIN_EXIT_TILT_DEG))
    deep &= ((last(~solid, rr + wall, False) <= exit_ + int(np.ceil(wall * steep / p)))
             & (below >= exit_ - int(np.ceil(2.0 * rr * steep / p))))
    lab, n = ndimage.label(deep)
    if n == 0:
        return out
    k = np.argwhere(lab)
    kl = lab[lab > 0]
    cand = origin + (k + 0.5) * p
    bottom = origin[2] + (below[lab > 0] + 0.25) * p
    first = np.unique(kl, return_index=True)[1]                      # one point of each region
    owner = np.repeat(np.arange(len(cav_verts)), [x.shape[0] for x in cav_verts])
    cav_of = owner[cKDTree(np.concatenate(cav_verts)).query(cand[first])[1]]
    mine = cav_of[kl - 1]
    for j, vk in enumerate(cav_verts):
        sel = np.flatnonzero(mine == j)
        if sel.size == 0:
            continue
        cj = cand[sel]
        i0 = int(np.argmin(cj[:, 2]))
        out[j].append((cj[i0], float(bottom[sel[i0]])))
        zlo, zhi = float(vk[:, 2].min()), float(vk[:, 2].max())
        far = np.flatnonzero((np.linalg.norm(cj[:, :2] - cj[i0, :2], axis=1) >= 6.0 * r)
                             & (cj[:, 2] <= zlo + 0.25 * (zhi - zlo)))
        if far.size:
            i1 = int(far[np.argmin(cj[far, 2])])
            out[j].append((cj[i1], float(bottom[sel[i1]])))
    return out


#: the drill's sides keep this many voxels off the planes through the voxel centres
DRILL_OFF_VOX = 0.1


def _drill_box(top: np.ndarray, r: float, p: float, origin: np.ndarray, bottom: float) -> tuple:
    """The box (x0, x1, y0, y1, z0, z1) mm of the drain drill of half-side r around the
    voxel centre top (3,) of the grid (voxels of edge p, corner origin), from z = bottom
    (:func:`_drain_points`) to the voxels' boundary plane p / 2 under top; a side closer
    than DRILL_OFF_VOX / 2 voxels to a plane through voxel centres moves out to
    DRILL_OFF_VOX from it (the half-side stays under r + 0.15 p); rounded to float32. The
    cavity's vertices lie on grid lines through the voxel centres: a drill face on such a
    plane would hold the cavity's edges, and a boolean of coincident planes leaves
    triangles that touch without sharing vertices."""
    def side(x, k, out):
        c = (x - origin[k]) / p - 0.5                 # in voxel-centre indices
        if abs(c - np.rint(c)) < 0.5 * DRILL_OFF_VOX:
            x = origin[k] + (np.rint(c) + 0.5 + out * DRILL_OFF_VOX) * p
        return float(np.float32(x))
    z1 = float(np.float32(top[2] - 0.5 * p))
    return (side(top[0] - r, 0, -1), side(top[0] + r, 0, 1), side(top[1] - r, 1, -1), side(top[1] + r, 1, 1),
            float(np.float32(bottom)), z1)


def _drill(box: tuple):
    """The vertical drill (manifold3d box) box = (x0, x1, y0, y1, z0, z1) mm (see
    :func:`_drill_box`). Its sides lie on the planes x = const and y = const at float32
    values, so every triangle a boolean cuts from one side has the same float32
    coordinate there: exactly coplanar, as strict checkers decide exactly (Open3D's
    is_self_intersecting, whose Moller test misjudges triangles coplanar up to float32
    rounding on a slanted plane, isl-org/Open3D#6462: a faceted cylinder's slanted sides
    made such false positives in every hole)."""
    import manifold3d
    x0, x1, y0, y1, z0, z1 = box
    return manifold3d.Manifold.cube((x1 - x0, y1 - y0, z1 - z0)).translate((x0, y0, z0))


def _hole_floor(cv: np.ndarray, top: np.ndarray, r: float) -> float:
    """Where a drain hole of half-side r under top (3,) opens into its cavity (vertices cv
    (K, 3) mm): the lowest cavity vertex over the hole's square under top's height, mm
    (top's height when none is: the hole opens there)."""
    over = cv[(np.abs(cv[:, 0] - top[0]) <= r) & (np.abs(cv[:, 1] - top[1]) <= r) & (cv[:, 2] <= top[2])]
    return float(over[:, 2].min()) if over.shape[0] else float(top[2])


def hollow(v: np.ndarray, f: np.ndarray, wall: float, *, drain: float = 3.0, max_cells: int = 320,
           min_cavity: float | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Hollow a closed solid (mm, bed at z = 0) for resin printing: every core thicker than
    2 wall becomes a cavity at least wall (mm) from the outer surface, drained by vertical
    square holes drain (mm) wide from the cavity down through the bottom.

    The cavity is the region farther than a level from the surface (:func:`_distance_field`:
    exact distances to the surface where marching cubes cuts the field, on voxels of
    max(wall / 4, the longest side / max_cells)): the level starts at wall + a tenth of a
    voxel, and the smallest distance from a cavity vertex to the outer surface is measured
    (exact point to triangle); where it is below wall the level grows by the shortfall and a
    quarter voxel, up to HOLLOW_TRIES times (MeshError after). Cavities smaller than
    min_cavity mm^3 (default (2 wall)^3) are left solid. The drain holes
    (:func:`_drain_points`, :func:`_drill_box`) start where the drill's top fits inside
    the cavity and go down to where the drill comes out of the solid through a bottom,
    keeping wall to the outer surface on the way, so they thin no wall: at the lowest such
    point, and a second (the air inlet) 3 drain diameters away where the cavity is wide
    enough. A cavity without such a point (narrower than the drill everywhere, or over no
    clean way out) is left solid. Booleans by manifold3d, so the result is one closed
    manifold body with the cavities open to the outside. Returns (vertices (V, 3) float64
    mm, faces (F, 3) int64, info) with info: wall_mm, voxel_mm, cavities, holes, drain_mm,
    volume_before_mm3, volume_after_mm3, resin_saved_mm3, resin_saved (0..1), min_wall_mm
    (the smallest distance measured from a cavity vertex to the outer surface: the wall
    between the cavity and the outside, away from the drain holes), too_narrow (cavities
    left solid: no drain hole fits), drain_above_floor_mm (the most a cavity's lowest
    hole opens above the cavity's lowest point, :func:`_hole_floor`: resin under it drains
    only with the print turned), drills_mm (each hole's box [x0, x1, y0, y1, z0, z1] mm),
    tries (of the level), bodies (of the result).
    """
    import manifold3d

    from .repair import point_distances
    v = np.asarray(v, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    p = max(wall / 4.0, float((hi - lo).max()) / max_cells)
    r = 0.5 * drain
    origin, field, air = _distance_field(v, f, p)
    solid = _manifold(v, f)
    vol0 = float(solid.volume())
    info = {"wall_mm": float(wall), "voxel_mm": p, "cavities": 0, "holes": 0, "drain_mm": float(drain),
            "volume_before_mm3": vol0, "volume_after_mm3": vol0, "resin_saved_mm3": 0.0, "resin_saved": 0.0,
            "min_wall_mm": None, "too_narrow": 0, "drain_above_floor_mm": None, "drills_mm": []}
    lim = (2.0 * wall) ** 3 if min_cavity is None else float(min_cavity)
    level = wall + 0.1 * p
    for tries in range(1, HOLLOW_TRIES + 1):
        dist = field(level, level + _drill_reach(r, p))
        cav, cav_verts, cvv = _cavities(dist, level, origin, p, lim)
        if not cav:
            return v, np.asarray(f, np.int64), info
        gaps = point_distances(cvv, v, f)
        gap = float(gaps.min())
        if gap >= wall:
            break
        level += wall - gap + 0.25 * p      # measured too thin somewhere: move the cavity inwards
    else:
        raise MeshError(f"hollow: could not keep a {wall:g} mm wall (measured {gap:.3g} mm)")
    starts = _drain_points(dist, air, level, origin, p, r, wall, cav_verts)
    ok = [j for j in range(len(cav)) if starts[j]]
    info["too_narrow"] = len(cav) - len(ok)
    if not ok:
        return v, np.asarray(f, np.int64), info
    at = np.cumsum([0] + [x.shape[0] for x in cav_verts])
    gap = float(min(gaps[at[j]:at[j + 1]].min() for j in ok))
    info["min_wall_mm"], info["tries"] = gap, tries
    cavity = manifold3d.Manifold.batch_boolean([cav[j] for j in ok], manifold3d.OpType.Add)
    holes = [h for j in ok for h in starts[j]]
    info["drain_above_floor_mm"] = max(_hole_floor(cav_verts[j], starts[j][0][0], r) - float(cav_verts[j][:, 2].min())
                                       for j in ok)
    boxes = [_drill_box(top, r, p, origin, bottom) for top, bottom in holes]
    info["drills_mm"] = [list(b) for b in boxes]
    drills = [_drill(b) for b in boxes]
    out = solid - cavity - manifold3d.Manifold.batch_boolean(drills, manifold3d.OpType.Add)
    if out.status() != manifold3d.Error.NoError or out.is_empty():
        raise MeshError("hollow: the boolean left no valid solid")
    vol1 = float(out.volume())
    info.update(cavities=len(ok), holes=len(holes), volume_after_mm3=vol1, resin_saved_mm3=vol0 - vol1,
                resin_saved=(vol0 - vol1) / vol0 if vol0 > 0 else 0.0, bodies=len(out.decompose()))
    vo, fo = _from_manifold(out)
    return vo, fo, info
