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

from .repair import MeshError, build_manifold, face_geometry

__all__ = ["flat_base", "vertex_normals", "vertex_areas", "wall_thickness", "thickness_report", "thin_core",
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
    for: min, area-weighted 1st and 5th percentiles, median, and the share of the surface
    area (0..1) thinner than each of THICKNESS_LIMITS_MM and than limit (when given)."""
    t = np.asarray(thickness, np.float64)
    w = np.asarray(areas, np.float64)
    order = np.argsort(t, kind="stable")
    ts, cw = t[order], np.cumsum(w[order])
    total = float(cw[-1]) if cw.size else 0.0

    def pct(p):
        if total <= 0:
            return float("nan")
        return float(ts[min(int(np.searchsorted(cw, p / 100.0 * total)), ts.size - 1)])

    def below(x):
        return float(w[t < x].sum() / total) if total > 0 else 0.0

    out = {"min_mm": float(ts[0]) if ts.size else float("nan"), "p1_mm": pct(1), "p5_mm": pct(5),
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


def wall_thickness(v: np.ndarray, f: np.ndarray, n: np.ndarray | None = None, *,
                   at: np.ndarray | None = None) -> np.ndarray:
    """Local wall thickness (V,) float64 at each vertex (or (K,) at the vertices at), in the
    units of v: the length of the chord along the inward vertex normal, from the vertex to
    where the ray leaves the solid (the first surface hit, Embree's ray caster through
    embreex on float32 coordinates centred on the mesh; an internal void counts as
    outside; see the module docs). The ray starts 1e-5 of the extent inside, so it never
    hits the vertex's own faces. inf where the ray finds no exit (never on a closed mesh,
    but floating point can let a ray slip through an edge) or the normal is undefined.
    n: the vertex normals when known (:func:`vertex_normals`)."""
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as e:
        raise MeshError(f"wall thickness needs Embree ({e}); pip install embreex") from None
    v = np.asarray(v, np.float64)
    if n is None:
        n = vertex_normals(v, f)
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene=scene, vertices=(v - c).astype(np.float32), indices=np.ascontiguousarray(f, np.int32))
    if at is not None:
        v, n = v[at], n[at]
    eps = 1e-5 * float(np.ptp(v, axis=0).max() or 1.0)
    hit = scene.run((v - c - eps * n).astype(np.float32), np.ascontiguousarray(-n, np.float32), output=1)
    t = np.where(hit["primID"] >= 0, hit["tfar"].astype(np.float64) + eps, np.inf)
    t[np.linalg.norm(n, axis=1) == 0] = np.inf
    return t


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
    k = a.sum(axis=1)
    keep = (k == 1) | (k == 2)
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
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    keys, inv = np.unique(np.concatenate([kp, kq]), return_inverse=True)
    n = keys.size
    g = coo_matrix((np.ones(rows.size, np.int8), (inv[:rows.size], inv[rows.size:])), shape=(n, n))
    lab = connected_components(g, directed=False)[1][inv[:rows.size]]
    loops = np.bincount(lab, weights=seg)
    return abs(total), int((loops * np.sign(total) > 0).sum())


def bed_contact(v: np.ndarray, f: np.ndarray, *, layer: float = FIRST_LAYER_MM) -> dict:
    """The print's footprint on the bed (mesh in mm, bed at z = min z): area_mm2, the area of
    the cross-section at half the first layer's height (:func:`plane_section`), islands,
    the separate contact regions, at_z_mm, and footprint_mm2, the xy bounding-box area of
    the whole print."""
    v = np.asarray(v)
    lo, hi = v.min(axis=0), v.max(axis=0)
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


def _cavities(dist: np.ndarray, level: float, origin: np.ndarray, p: float, lim: float, drain: float):
    """Cavity solids {dist > level} of the distance grid (voxel centres origin + (i + 1/2) p):
    (manifold3d solids of at least lim mm^3, their drain-hole points (lowest vertex, and a
    second one 3 drain diameters away in the lowest quarter when there is one), all cavity
    vertices (N, 3))."""
    from .extract import mesh_dense
    from .repair import clean, face_components, face_geometry
    if not (dist > level).any():
        return [], [], np.zeros((0, 3))
    cvi, cfi = mesh_dense((level - dist).astype(np.float32))        # negative in the cavity: outward faces
    c = clean(origin + (cvi + 0.5) * p, cfi, keep="all", min_faces=0)
    lab = face_components(c.vertices, c.faces)
    vol_c = np.bincount(lab, weights=face_geometry(c.vertices, c.faces)[1]) / 6.0
    cav, holes, verts = [], [], []
    for k in np.flatnonzero(vol_c >= lim):
        fk = c.faces[lab == k]
        vk = c.vertices[np.unique(fk.ravel())]
        cav.append(_manifold(c.vertices, fk))
        verts.append(vk)
        low = vk[np.argmin(vk[:, 2])]
        holes.append(low)
        far = vk[(np.linalg.norm(vk[:, :2] - low[:2], axis=1) >= 3.0 * drain)
                 & (vk[:, 2] <= low[2] + 0.25 * (vk[:, 2].max() - low[2]))]
        if far.shape[0]:
            holes.append(far[np.argmin(far[:, 2])])
    return cav, holes, (np.concatenate(verts) if verts else np.zeros((0, 3)))


def hollow(v: np.ndarray, f: np.ndarray, wall: float, *, drain: float = 3.0, max_cells: int = 320,
           min_cavity: float | None = None) -> tuple[np.ndarray, np.ndarray, dict]:
    """Hollow a closed solid (mm, bed at z = 0) for resin printing: every core thicker than
    2 wall becomes a cavity at least wall (mm) from the outer surface, drained by vertical
    holes of diameter drain (mm) from the cavity's lowest points down through the bottom.

    The cavity is the region farther than a level from the surface by the Euclidean
    distance transform (scipy.ndimage) of a voxelisation (surface voxels count as outside),
    with voxels of max(wall / 4, the longest side / max_cells): the level starts at wall +
    a tenth of a voxel (the measured walls come out about a tenth of a voxel under the level), and the smallest distance from a cavity vertex to the outer surface is
    measured (pymeshlab, exact point to triangle); where it is below wall the level grows by
    the shortfall and a quarter voxel, up to HOLLOW_TRIES times (MeshError after). Cavities
    smaller than min_cavity mm^3 (default (2 wall)^3) are left solid. Each
    cavity gets a hole at its lowest point and, 3 drain diameters or more away, a second
    (the air inlet) where it is wide enough. Booleans by manifold3d, so the result is one
    closed manifold body with the cavities open to the outside. Returns (vertices (V, 3)
    float64 mm, faces (F, 3) int64, info) with info: wall_mm, voxel_mm, cavities, holes,
    drain_mm, volume_before_mm3, volume_after_mm3, resin_saved_mm3, resin_saved (0..1),
    min_wall_mm (the smallest distance measured from a cavity vertex to the outer surface,
    before the drain holes), tries (of the level), bodies (of the result).
    """
    import manifold3d
    from scipy import ndimage

    from .repair import point_distances
    v = np.asarray(v, np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    p = max(wall / 4.0, float((hi - lo).max()) / max_cells)
    origin = lo - 1.5 * p
    shape = tuple(int(x) for x in np.ceil((hi - lo) / p).astype(np.int64) + 4)
    pts = _surface_points(v, f, 0.5 * p)
    idx = np.floor((pts - origin) / p).astype(np.int64)
    shell = np.zeros(shape, bool)
    shell[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    inside = ndimage.binary_fill_holes(shell) & ~shell
    dist = ndimage.distance_transform_edt(inside) * p
    solid = _manifold(v, f)
    vol0 = float(solid.volume())
    info = {"wall_mm": float(wall), "voxel_mm": p, "cavities": 0, "holes": 0, "drain_mm": float(drain),
            "volume_before_mm3": vol0, "volume_after_mm3": vol0, "resin_saved_mm3": 0.0, "resin_saved": 0.0,
            "min_wall_mm": None}
    lim = (2.0 * wall) ** 3 if min_cavity is None else float(min_cavity)
    level = wall + 0.1 * p
    for tries in range(1, HOLLOW_TRIES + 1):
        cav, holes, cvv = _cavities(dist, level, origin, p, lim, drain)
        if not cav:
            return v, np.asarray(f, np.int64), info
        gap = float(point_distances(cvv, v, f).min())
        if gap >= wall:
            break
        level += wall - gap + 0.25 * p      # measured too thin somewhere: move the cavity inwards
    else:
        raise MeshError(f"hollow: could not keep a {wall:g} mm wall (measured {gap:.3g} mm)")
    info["min_wall_mm"], info["tries"] = gap, tries
    cavity = manifold3d.Manifold.batch_boolean(cav, manifold3d.OpType.Add)
    r = 0.5 * drain
    drills = [manifold3d.Manifold.cylinder(float(h[2] - lo[2] + 1.0 + r), r, -1.0, 24, False).translate(
        [float(h[0]), float(h[1]), float(lo[2] - 1.0)]) for h in holes]
    out = solid - cavity - manifold3d.Manifold.batch_boolean(drills, manifold3d.OpType.Add)
    if out.status() != manifold3d.Error.NoError or out.is_empty():
        raise MeshError("hollow: the boolean left no valid solid")
    vol1 = float(out.volume())
    info.update(cavities=len(cav), holes=len(holes), volume_after_mm3=vol1, resin_saved_mm3=vol0 - vol1,
                resin_saved=(vol0 - vol1) / vol0 if vol0 > 0 else 0.0, bodies=len(out.decompose()))
    vo, fo = _from_manifold(out)
    return vo, fo, info
