"""qjulia's quadric collapse (qjulia.meshing.simplify) and the exact distances
(qjulia.meshing.distance): kernels against their numpy twins, the topology guarantees
(link condition, genus, components), the guards, locks, determinism, and the error bound
measured both ways, checked against pymeshlab's distance measurement."""
import dataclasses

import numba
import numpy as np
import pytest
import trimesh

from qjulia import Scene
from qjulia.meshing import distance as D
from qjulia.meshing import repair
from qjulia.meshing import simplify as S
from qjulia.meshing.extract import mesh_dense
from qjulia.meshing.pipeline import mesh
from conftest import EXAMPLES


def torus(n=40):
    R, r, half = 0.9, 0.35, 1.5
    x = np.linspace(-half, half, n + 1) + 0.01234   # off the grid: no sample exactly on the level
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    vals = (np.sqrt((np.sqrt(X * X + Y * Y) - R) ** 2 + Z * Z) - r).astype(np.float32)
    v, f = mesh_dense(vals)
    return v * (2 * half / n) - half, np.ascontiguousarray(f, np.int32)


def icosphere(k=4):
    m = trimesh.creation.icosphere(subdivisions=k)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int32)


@pytest.fixture(scope="module")
def classic():
    """The raw marching-cubes mesh of examples/classic.toml at resolution 96, in mm."""
    s = Scene.from_toml(EXAMPLES / "classic.toml")
    r = mesh(dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=96)), simplify=False)
    return r.raw_vertices * r.scale, np.ascontiguousarray(r.raw_faces, np.int32), r.voxel * r.scale


# ----------------------------------------------------------------------------
# kernels and their twins

def test_quadrics_normals_and_placement_equal_their_twins(classic):
    v, f, _ = classic
    Q = np.zeros((len(v), 10))
    vn = np.zeros((len(v), 3))
    S._setup_nb(v, f, Q, vn)
    Qn = S.face_quadrics_np(v, f)
    assert np.allclose(Q, Qn, rtol=1e-12, atol=1e-12 * np.abs(Qn).max())
    assert np.allclose(vn, S.vertex_normals(v, f), atol=1e-12)
    # placements of every edge's summed quadric
    e = np.stack([f[:, 0], f[:, 1]], axis=1)
    q = Q[e[:, 0]] + Q[e[:, 1]]
    m = 0.5 * (v[e[:, 0]] + v[e[:, 1]])
    p, c = np.empty((len(q), 3)), np.empty(len(q))
    S._placement_nb(q, m, p, c)
    pn, cn = S.placement_np(q, m)
    assert np.allclose(p, pn, rtol=0, atol=1e-9 * np.abs(v).max())
    assert np.allclose(c, cn, rtol=1e-6, atol=1e-12 * np.abs(Q[:, 9]).max())
    # a singular quadric (one plane) falls back to the midpoint direction: still finite
    one = np.zeros((1, 10))
    one[0, 5] = 1.0      # the plane z = 0
    p1, c1 = S.placement_np(one, np.array([[0.3, 0.2, 0.5]]))
    assert np.allclose(p1, [[0.3, 0.2, 0.0]], atol=1e-3) and c1[0] < 1e-5


def test_point_triangle_kernel_equals_its_twin():
    rng = np.random.default_rng(3)
    n = 4000
    a, b, c = rng.normal(size=(3, n, 3))
    c[:50] = a[:50] + 0.5 * (b[:50] - a[:50])      # degenerate (collinear) triangles
    b[50:60] = a[50:60]                            # and a repeated corner
    p = rng.normal(size=(n, 3)) * 2
    p[100:200] = a[100:200] + 0.3 * (b[100:200] - a[100:200]) + 0.2 * (c[100:200] - a[100:200])   # on the face
    d = np.array([np.sqrt(D._pt_tri_d2(*p[i], *a[i], *b[i], *c[i])) for i in range(n)])
    dn = D.point_triangle_np(p, a, b, c)
    assert np.allclose(d, dn, rtol=1e-12, atol=1e-12)
    assert np.allclose(d[100:200], 0, atol=1e-12)
    # a brute-force oracle: the minimum over a dense barycentric sample is never below it
    u = np.linspace(0, 1, 41)
    U, W = np.meshgrid(u, u)
    ok = U + W <= 1
    bary = np.stack([1 - U[ok] - W[ok], U[ok], W[ok]], axis=1)
    for i in range(60, 120):
        q = bary @ np.stack([a[i], b[i], c[i]])
        brute = np.sqrt(((q - p[i]) ** 2).sum(axis=1)).min()
        assert d[i] <= brute + 1e-12 and brute - d[i] < 0.05 * np.linalg.norm(b[i] - a[i]) + 0.05 * np.linalg.norm(c[i] - a[i])


def test_grid_distances_equal_brute_force():
    v, f = icosphere(3)
    rng = np.random.default_rng(0)
    n = 2000
    p = rng.normal(size=(n, 3))
    p *= (rng.random((n, 1)) * 3.0 + 0.01) / np.linalg.norm(p, axis=1, keepdims=True)   # inside and far out
    p = np.concatenate([p, v[:200] + 1e-9, [[50.0, -40.0, 3.0]]])
    brute = D.distance_to_surface_np(p, v, f)     # the brute-force reference, once for the three cells
    for cell in (None, 0.05, 10.0):     # tiny cells (long searches), default, one cell
        d = D.distance_to_surface(p, v, f, cell=cell)
        assert np.allclose(d, brute, rtol=1e-12, atol=1e-12)


def test_candidate_kernel_equals_its_twin():
    """Bounds from candidate lists (groups with repeats and -1) = the numpy twin, and never
    under the exact distance."""
    v, f = icosphere(3)
    rng = np.random.default_rng(1)
    p = rng.normal(size=(3000, 3)) * 0.7
    start, items = D.csr(rng.integers(0, 40, len(f)), 40)          # 40 random groups of faces
    items = items.astype(np.int32)
    groups = rng.integers(-1, 40, (len(p), 3))
    groups[::7, 1] = groups[::7, 0]                                    # a group twice in a row
    groups[::11] = -1                                                  # no candidate at all
    d, t = D.candidate_distances(p, groups, start, items, v, f)
    dn, tn = D.candidate_distances_np(p, groups, start, items, v, f)
    assert np.array_equal(np.isinf(d), np.isinf(dn)) and np.isinf(d[::11]).all() and (t[::11] == -1).all()
    ok = np.isfinite(d)
    assert np.allclose(d[ok], dn[ok], rtol=1e-12, atol=1e-14) and np.array_equal(t, tn)
    assert np.all(d[ok] >= D.distance_to_surface_np(p[ok], v, f) - 1e-12)
    a, b, c = (v[f[t[ok], k]] for k in range(3))                       # the triangle named is at that distance
    assert np.allclose(D.point_triangle_np(p[ok], a, b, c), d[ok], rtol=1e-12, atol=1e-14)


def test_exact_within_a_bound_equals_brute_force():
    """The one-pass scan gives the exact distance from any finite upper bound, tight or
    loose by orders of magnitude (the bounds fall into several buckets)."""
    v, f = icosphere(3)
    rng = np.random.default_rng(2)
    p = rng.normal(size=(800, 3))
    p *= (rng.random((800, 1)) * 2.0 + 0.01) / np.linalg.norm(p, axis=1, keepdims=True)
    exact = D.distance_to_surface_np(p, v, f)
    for slack in (0.0, 1e-3, 0.5):
        ub = exact * (1.0 + slack * rng.random(len(p)) * 30.0) + slack
        assert np.allclose(D.exact_within(p, ub, v, f), exact, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError):
        D.exact_within(p[:2], np.array([1.0, np.inf]), v, f)


def test_collapse_distances_are_exact_above_the_threshold(classic):
    """The raw -> simplified distances of the error check (collapse_distances) against the
    exact grid on a real collapse: never under the exact distance, equal to it wherever
    either is over the threshold, and at most the threshold elsewhere; threshold 0 is exact
    everywhere."""
    v, f, vox = classic
    tol = 0.3 * vox
    vs, fs, qi = S.simplify_qem(v, f, S.SimplifySettings(max_cost=(1.25 * tol) ** 2, max_dist=0.7 * tol))
    exact = D.TriangleGrid(vs, fs).distances(v)
    for thr in (0.0, 0.3 * tol, 0.65 * tol, 2.0 * tol):
        d = D.collapse_distances(v, f, vs, fs, qi["vertex_map"], thr)
        assert np.all(d >= exact - 1e-12 * vox)
        over = (exact > thr) | (d > thr)
        assert np.array_equal(d[over], exact[over]) and np.all(d[~over] <= thr)
        assert (over.sum() > 0) == (exact.max() > thr)
    assert 0 < (exact > 0.3 * tol).sum() < len(v)             # the thresholds above did split the vertices
    # a wrong vertex map makes the bounds loose, never the result wrong (the map only steers the cost)
    bad = np.roll(qi["vertex_map"], 1000)
    d = D.collapse_distances(v, f, vs, fs, bad, 0.65 * tol)
    over = (exact > 0.65 * tol) | (d > 0.65 * tol)
    assert np.array_equal(d[over], exact[over]) and np.all(d[~over] <= 0.65 * tol) and np.all(d >= exact - 1e-12)


def test_distances_agree_with_pymeshlab(classic):
    """The exact grid distances against pymeshlab's Hausdorff filter (repair.distances), both
    ways, on a simplified mesh."""
    v, f, vox = classic
    vs, fs, _ = S.simplify_qem(v, f, S.SimplifySettings(max_cost=(0.5 * vox) ** 2))
    d_ab, pts, d_ba = D.distances(v, f, vs, fs)
    m_ab, m_pts, m_ba = repair.distances(v, f, vs, fs)
    assert np.array_equal(pts, m_pts)
    ext = float(np.abs(v).max())
    assert np.abs(d_ab - m_ab).max() < 1e-6 * ext and np.abs(d_ba - m_ba).max() < 1e-6 * ext
    assert d_ab.max() > 0.05 * vox      # the simplification did move the surface


def test_closed_samples_are_each_edge_once(classic):
    v, f, _ = classic
    full = D.surface_samples(v, f)
    once = D.surface_samples(v, f, closed=True)
    assert len(once) == len(v) + len(f) + 3 * len(f) // 2
    assert np.array_equal(np.unique(full, axis=0), np.unique(once, axis=0))
    idx = np.array([0, len(v) - 1, len(v), len(v) + len(f) - 1, len(v) + len(f), len(once) - 1])
    src = D.sample_sources(len(v), f, idx, closed=True)
    mids = v[src].mean(axis=1)
    assert np.allclose(once[idx[:2]], v[src[:2, 0]]) and np.allclose(once[idx[2:4]], mids[2:4])
    assert np.allclose(once[idx[4:]], 0.5 * (v[src[4:, 0]] + v[src[4:, 1]]))
    sf = D.sample_sources(len(v), f, np.arange(len(full)))
    assert np.allclose(full[len(v) + len(f):], 0.5 * (v[sf[len(v) + len(f):, 0]] + v[sf[len(v) + len(f):, 1]]))


def _refs(f, nv):
    nt = len(f)
    tdead = np.zeros(nt, np.uint8)
    rt, rv = np.empty(5 * nt, np.int32), np.empty(5 * nt, np.int8)
    ts, tc = np.empty(nv, np.int64), np.empty(nv, np.int64)
    S._compact_refs(f, tdead, nv, ts, tc, rt, rv)
    return tdead, ts, tc, rt, rv


def test_link_condition_and_guards_equal_their_twins(classic):
    v, f, _ = classic
    rng = np.random.default_rng(5)
    for vv, ff in ((v, f), torus(16), icosphere(1), (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
                                                    np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32))):
        nv = len(vv)
        tdead, ts, tc, rt, rv = _refs(ff, nv)
        mark = np.zeros(nv, np.int64)
        tn = np.zeros((len(ff), 3))
        for t in range(len(ff)):
            tn[t] = S._tri_shape(*vv[ff[t, 0]], *vv[ff[t, 1]], *vv[ff[t, 2]])[:3]
        vn = S.vertex_normals(vv, ff)
        picks = rng.choice(len(ff), size=min(300, len(ff)), replace=False)
        seen = {True: 0, False: 0}
        for k, t in enumerate(picks):
            j = int(rng.integers(3))
            i0, i1 = int(ff[t, j]), int(ff[t, (j + 1) % 3])
            k0, k1 = np.int32(i0), np.int32(i1)     # the kernels' int32 ids, as simplify passes them: no second compile
            got = S._link_ok(ff, tdead, ts, tc, rt, mark, 2 * k + 2, k0, k1)
            assert got == S.link_ok_np(ff, i0, i1)
            seen[got] += 1
            p = 0.5 * (vv[i0] + vv[i1]) + rng.normal(size=3) * 0.5 * np.linalg.norm(vv[i0] - vv[i1])
            for mc, mq in ((0.5, 0.05), (-2.0, 0.3), (0.9, 0.0)):
                g0 = S._fan_ok(ff, tdead, ts, tc, rt, rv, vv, tn, vn, k0, k1, *p, mc, mq, -2.0)
                g1 = S._fan_ok(ff, tdead, ts, tc, rt, rv, vv, tn, vn, k1, k0, *p, mc, mq, -2.0)
                assert (g0 == 0 and g1 == 0) == S.guards_ok_np(vv, ff, i0, i1, p, min_cos=mc, min_quality=mq)
        if len(ff) == 4:
            assert seen[True] == 0          # a tetrahedron: no edge may collapse
    lock = np.zeros(len(v), np.uint8)
    tdead, ts, tc, rt, rv = _refs(f[:-40], len(v))   # an open piece
    S._lock_boundary(f[:-40], ts, tc, rt, rv, np.zeros(len(v), np.int64), lock)
    assert np.array_equal(lock.astype(bool), S.boundary_vertices(f[:-40], len(v))) and lock.sum() > 0


def test_edge_buckets_and_components_equal_their_twins(classic):
    v, f, _ = classic
    rng = np.random.default_rng(1)
    for ff in (f, f[rng.permutation(len(f))[: len(f) - 7]], np.concatenate([f, f[:5], f[:3, ::-1], np.array([[4, 4, 9]], np.int32)])):
        k = np.sort(repair.edge_keys_np(ff, v.shape[0]))
        assert tuple(repair._edge_buckets_nb(ff, v.shape[0])) == repair.edge_runs_np(k)
    vt, ft = torus(20)
    both_v = np.concatenate([v, vt + 100.0, [[0.0, 0.0, 0.0]]])      # two pieces and an unused vertex
    both_f = np.concatenate([f, ft + len(v)])
    for ff in (both_f, both_f[::-1].copy()):
        assert np.array_equal(repair.face_components(both_v, ff), repair.face_components_np(both_v, ff))


# ----------------------------------------------------------------------------
# the simplifier

@pytest.mark.parametrize("case", ["torus", "classic", "two-pieces"])
def test_topology_is_kept_at_any_reduction(case, classic):
    """Genus, components and validity survive collapsing almost everything (the link
    condition and the tetrahedron rule); a target below the minimum stops there."""
    if case == "torus":
        v, f = torus(24)
    elif case == "classic":
        v, f, _ = classic
    else:
        v1, f1 = icosphere(3)
        v2, f2 = torus(16)
        v, f = np.concatenate([v1, v2 + 5.0]), np.concatenate([f1, f2 + len(v1)]).astype(np.int32)
    c0 = repair.check_mesh(v, f)
    assert c0.ok
    for target in (len(f) // 4, 40, 4):
        vs, fs, info = S.simplify_qem(v, f, S.SimplifySettings(target_faces=target, min_quality=0.0, min_cos=-2.0,
                                                               min_cos0=-2.0))
        c = repair.check_mesh(vs, fs)
        assert c.ok, (target, c)
        assert c.genus == c0.genus and c.components == c0.components, (target, c, c0)
        assert info["faces"] == len(fs) and (len(fs) <= max(target, 0) * 1.5 or target < 100)


def test_tetrahedron_is_not_collapsed():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)
    vs, fs, info = S.simplify_qem(v, f, S.SimplifySettings(target_faces=1, min_quality=0.0, min_cos=-2.0,
                                                           min_cos0=-2.0))
    assert len(fs) == 4 and info["collapses"] == 0 and repair.check_mesh(vs, fs).ok


def test_normal_guard_refuses_a_fold():
    """A flat square fan: moving the centre past the rim flips faces, which the guard refuses;
    a small move is allowed."""
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    v = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(ang), np.sin(ang), 0 * ang], axis=1)])
    f = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)], np.int32)
    tdead, ts, tc, rt, rv = _refs(f, len(v))
    tn = np.tile([0.0, 0.0, 1.0], (len(f), 1))
    vn = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    # collapse edge (0, 1) to a point beyond vertex 4 (the far rim): faces around 0 fold over
    far = np.array([-1.5, 0.0, 0.0])
    i0, i1 = np.int32(0), np.int32(1)       # int32 ids, as simplify passes them (one compiled signature)
    assert S._fan_ok(f, tdead, ts, tc, rt, rv, v, tn, vn, i0, i1, *far, 0.5, 0.0, -2.0) == 2
    assert not S.guards_ok_np(v, f, 0, 1, far, min_cos=0.5, min_quality=0.0)
    near = np.array([0.2, 0.0, 0.0])
    assert S._fan_ok(f, tdead, ts, tc, rt, rv, v, tn, vn, i0, i1, *near, 0.5, 0.0, -2.0) == 0
    # lifted out of the plane by 80 degrees of normal turn: refused by the normal cone too
    up = np.array([0.0, 0.0, 3.0])
    assert S._fan_ok(f, tdead, ts, tc, rt, rv, v, tn, vn, i0, i1, *up, -2.0, 0.0, 0.5) == 2


def test_locked_vertices_and_open_boundaries_are_kept(classic):
    v, f, vox = classic
    locked = v[:, 0] < np.median(v[:, 0])
    vs, fs, info = S.simplify_qem(v, f, S.SimplifySettings(max_cost=vox ** 2), locked=locked)
    vm = info["vertex_map"]
    assert np.array_equal(vs[vm[locked]], v[locked])             # same positions
    assert len(np.unique(vm[locked])) == locked.sum()             # none merged
    keep = locked[f].all(axis=1)                                  # faces among locked vertices survive
    assert set(map(tuple, vm[f[keep]])) <= set(map(tuple, fs))
    assert len(fs) < 0.8 * len(f) and repair.check_mesh(vs, fs).ok
    # an open piece: its boundary edges come out as they were
    cut = f[v[f].mean(axis=1)[:, 2] < np.median(v[:, 2])]
    vo, fo = repair.compact(v, cut)
    bnd = S.boundary_vertices(fo, len(vo))
    vs, fs, info = S.simplify_qem(vo, fo, S.SimplifySettings(max_cost=vox ** 2))
    vm = info["vertex_map"]
    assert np.array_equal(vs[vm[bnd]], vo[bnd]) and len(fs) < 0.8 * len(fo)
    def boundary_edges(ff, nv):
        k = repair.edge_keys_np(ff, nv) >> 1
        u, cnt = np.unique(k, return_counts=True)
        return set(u[cnt == 1].tolist())
    e0 = {tuple(sorted((int(vm[a]), int(vm[b])))) for a, b in (divmod(x, len(vo)) for x in boundary_edges(fo, len(vo)))}
    e1 = {tuple(sorted(divmod(x, len(vs)))) for x in boundary_edges(fs, len(vs))}
    assert e0 == e1


def test_deterministic_with_any_thread_count(classic):
    v, f, vox = classic
    st = S.SimplifySettings(max_cost=(0.3 * vox) ** 2, max_dist=0.2 * vox)
    n0 = numba.get_num_threads()
    out = []
    try:
        for nt in sorted({1, n0}):
            numba.set_num_threads(nt)
            for bricks in (1, 4):
                vs, fs, _ = S.simplify_qem(v, f, st, bricks=bricks)
                out.append((bricks, vs.tobytes(), fs.tobytes()))
            d = D.distance_to_surface(v, vs, fs)
            out.append(("d", d.tobytes(), b""))
    finally:
        numba.set_num_threads(n0)
    by = {}
    for k, a, b in out:
        by.setdefault(k, set()).add((a, b))
    assert all(len(x) == 1 for x in by.values())
    vs, fs, info = S.simplify_qem(v, f, st, bricks=4)
    assert info["bricks"] == 4 and repair.check_mesh(vs, fs).ok


def test_the_bricks_and_the_seam_pass_share_one_compiled_collapse(classic):
    """The bricks' collapse is _collapse itself, called on each brick's slices from Python
    with the seam pass's argument types: one compiled signature, and no other kernel of the
    module links the collapse's code (a brick kernel calling it did, and paid for its
    optimisation a second time on a fresh cache)."""
    v, f, vox = classic
    st = S.SimplifySettings(max_cost=(0.3 * vox) ** 2, max_dist=0.2 * vox)
    for bricks in (1, 4):
        assert S.simplify_qem(v, f, st, bricks=bricks)[2]["bricks"] == bricks
    assert len(S._collapse.signatures) == 1, S._collapse.signatures
    for name in dir(S):
        d = getattr(S, name)
        if isinstance(d, numba.core.dispatcher.Dispatcher) and name != "_collapse":
            assert not any("8simplify9_collapse" in d.inspect_llvm(sig) for sig in d.signatures), name


def test_slabs_keep_the_bound_and_the_topology(classic):
    """Slabs simplified apart, then their seams: still valid, same genus, within the bound."""
    v, f, vox = classic
    tol = 0.3 * vox
    c0 = repair.check_mesh(v, f)
    for bricks in (1, 3, 8):
        vs, fs, info = S.simplify_qem(v, f, S.SimplifySettings(max_cost=(1.25 * tol) ** 2, max_dist=0.7 * tol),
                                      bricks=bricks)
        c = repair.check_mesh(vs, fs)
        assert c.ok and c.genus == c0.genus and len(fs) < 0.7 * len(f)
        d_ab, _, d_ba = D.distances(v, f, vs, fs)
        assert max(d_ab.max(), d_ba.max()) <= tol, bricks


def test_the_near_guard_bounds_the_ridges(classic):
    """Without the guard on the raw positions (max_dist) some raw vertices end up far outside
    the cost bound; with it the measured distances stay within it."""
    v, f, vox = classic
    tol = 0.05 * vox
    res = {}
    for name, md in (("guard", 0.7 * tol), ("none", np.inf)):
        vs, fs, info = S.simplify_qem(v, f, S.SimplifySettings(max_cost=(2.0 * tol) ** 2, max_dist=md))
        res[name] = D.distance_to_surface(v, vs, fs).max() / tol
        if name == "guard":
            assert info["rejected_distance"] > 0
    assert res["guard"] <= 1.0 < res["none"], res


# ----------------------------------------------------------------------------
# simplify_to_error: the bound both ways, the protection pass, the engines

def test_simplify_to_error_meets_the_bound_both_ways(classic):
    v, f, vox = classic
    for tol in (0.1 * vox, 0.4 * vox):
        vs, fs, info = repair.simplify_to_error(v, f, tol)
        assert info["simplified"] and info["engine"] == "qem" and len(fs) < len(f)
        d_ab, _, d_ba = repair.distances(v, f, vs, fs)       # pymeshlab's measurement
        assert max(d_ab.max(), d_ba.max()) <= tol * (1 + 1e-6)
        ab, ba = info["hausdorff"][-1]
        assert np.isclose(ba, d_ba.max(), rtol=1e-6)
        # raw -> simplified: exact once over PROTECT_AT of the bound, a bound under it below
        assert ab >= d_ab.max() * (1 - 1e-6)
        assert np.isclose(ab, d_ab.max(), rtol=1e-6) or ab <= repair.PROTECT_AT * tol


@pytest.mark.parametrize("certify", [False, True], ids=["sampled", "certified"])
def test_protection_pass_when_pass_one_overshoots(classic, monkeypatch, certify):
    """A deliberately loose first pass (cost cap 2x, no near guard) overshoots; pass 2 locks
    the raw vertices around the outliers and its samples land within the bound. By default
    (the samples judge) pass 2 is accepted and no bound is computed; with certify its
    certified bound does not land within (raw triangles are 10x the tolerance here), so
    pass 3 locks around the faces whose bound is over and lands within it."""
    v, f, vox = classic
    tol = 0.05 * vox
    monkeypatch.setattr(repair, "QEM_COST_AT", 2.0)
    monkeypatch.setattr(repair, "QEM_NEAR_AT", np.inf)
    vs, fs, info = repair.simplify_to_error(v, f, tol, certify=certify)
    assert info["passes"] == 2 + certify and info["pass2"] == "locked" and info["locked_vertices"] > 0
    assert max(info["hausdorff"][0]) > tol >= max(info["hausdorff"][1])
    if certify:
        assert info["hausdorff_bound"][0] is None
        assert max(info["hausdorff_bound"][1]) > tol >= max(info["hausdorff_bound"][2]) >= max(info["hausdorff"][2])
    else:
        assert "hausdorff_bound" not in info
    assert info["simplified"] and repair.check_mesh(vs, fs).ok
    d_ab, _, d_ba = repair.distances(v, f, vs, fs)
    assert max(d_ab.max(), d_ba.max()) <= tol * (1 + 1e-6)


def test_pymeshlab_engine_is_selectable(classic):
    v, f, vox = classic
    vs, fs, info = repair.simplify_to_error(v, f, 0.4 * vox, engine="pymeshlab")
    assert info["engine"] == "pymeshlab" and info["simplified"] and repair.check_mesh(vs, fs).ok
    with pytest.raises(ValueError, match="simplifier"):
        repair.simplify_to_error(v, f, 0.4 * vox, engine="meshoptimizer")
    for engine in ("qem", "pymeshlab"):
        vs, fs = repair.simplify_faces(v, f, len(f) // 3, engine=engine)
        assert repair.check_mesh(vs, fs).ok and abs(len(fs) - len(f) // 3) < 0.1 * len(f)
