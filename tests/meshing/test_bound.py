"""The certified Hausdorff bound of the simplifier (qjulia.meshing.bound): never under a dense
lattice of exact distances, both ways, on a collapse of a torus and on hand-built meshes whose
worst point is inside a face (where vertex, centroid and edge-midpoint samples miss it); the
kernels equal to their numpy twins; and the acceptance refusing what only the samples pass."""
import numpy as np
import pytest

from qjulia.meshing import bound as Bd
from qjulia.meshing import repair
from qjulia.meshing.distance import TriangleGrid, distance_to_surface_np, surface_samples
from qjulia.meshing.simplify import SimplifySettings, simplify_qem
from test_simplify import torus


def lattice_max(va, fa, vb, fb, n=24, rand=200, seed=0):
    """Largest exact distance from a barycentric lattice (n steps an edge) and `rand` random
    points on every face of A to the surface of B (a lower bound of the one-sided maximum)."""
    va = np.asarray(va, np.float64)
    p = va[np.asarray(fa)]
    ij = np.array([(i, j) for i in range(n + 1) for j in range(n + 1 - i)], np.float64) / n
    u = np.random.default_rng(seed).random((rand, 2))
    u[u.sum(axis=1) > 1] = 1 - u[u.sum(axis=1) > 1]
    w = np.concatenate([ij, u])
    pts = (p[:, None, 0] + w[None, :, :1] * (p[:, None, 1] - p[:, None, 0])
           + w[None, :, 1:] * (p[:, None, 2] - p[:, None, 0])).reshape(-1, 3)
    return float(TriangleGrid(vb, fb).distances(pts).max())


def prism(poly, length=2.0, nz=1):
    """A closed, outward-wound prism: the polygon poly (K, 2) in the x-y plane (star-shaped
    from its first corner) extruded along z over [0, length] in nz slices."""
    poly = np.asarray(poly, np.float64)
    k = len(poly)
    z = np.linspace(0.0, length, nz + 1)
    v = np.array([[x, y, zz] for zz in z for x, y in poly])
    f = []
    for s in range(nz):
        for i in range(k):
            a, b = s * k + i, s * k + (i + 1) % k
            f += [[a, b, b + k], [a, b + k, a + k]]
    for i in range(1, k - 1):                       # the caps: fans from corner 0
        f.append([0, i + 1, i])
        f.append([nz * k, nz * k + i, nz * k + i + 1])
    f = np.array(f, np.int32)
    if repair.signed_volume(v, f) < 0:
        f = np.ascontiguousarray(f[:, ::-1])
    return v, f


#: the valley: a box whose top (y = 1) is notched down by DEPTH along the line x = NOTCH
NOTCH, DEPTH = 0.55, 0.3


def valley():
    """(raw: the notched prism in 6 slices, candidate: the plain box, 12 faces). The
    candidate's top face spans the notch: its farthest point from the raw surface lies on
    the line x = NOTCH, inside a face, away from every vertex, centroid and edge midpoint."""
    raw = prism([(NOTCH, 1.0 - DEPTH), (-1.0, 1.0), (-1.0, 0.0), (1.0, 0.0), (1.0, 1.0)], nz=6)
    box = prism([(-1.0, 1.0), (-1.0, 0.0), (1.0, 0.0), (1.0, 1.0)])
    return raw, box


def wall_max():
    """The exact farthest distance of the box's top (y = 1) from the notch's two walls, by a
    dense 1-D scan of the cross-section (x in [-1, 1])."""
    x = np.linspace(-1.0, 1.0, 200001)
    p = np.stack([x, np.ones_like(x)], axis=1)
    apex = np.array([NOTCH, 1.0 - DEPTH])

    def seg(a, b):
        t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
        return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)
    return float(np.minimum(seg(apex, np.array([-1.0, 1.0])), seg(apex, np.array([1.0, 1.0]))).max())


def test_the_hand_built_meshes_are_closed_and_the_samples_miss_the_valley():
    (v, f), (vs, fs) = valley()
    assert repair.check_mesh(v, f).ok and repair.check_mesh(vs, fs).ok and len(fs) == 12
    pts = surface_samples(vs, fs, closed=True)
    sampled = distance_to_surface_np(pts, v, f).max()
    true = lattice_max(vs, fs, v, f, n=60)
    assert true == pytest.approx(wall_max(), rel=1e-3)
    assert sampled < 0.95 * true          # the samples miss it by over 5 % (10 % here)


def test_the_bound_is_over_the_valley_that_the_samples_miss():
    """simplified -> raw: the bound is at least the lattice's maximum (and within 5 % of the
    exact one); the sampled figure main accepted by is under it. Catches: a bound that is the
    samples' maximum, a coverage proof that skips the boundary or area test."""
    (v, f), (vs, fs) = valley()
    b = Bd.hausdorff_bounds(v, f, vs, fs, eps=1e-3)
    d_raw, _, d_pts = repair._measure(v, f, vs, fs, TriangleGrid(v, f))
    wall = wall_max()
    assert d_pts.max() < 0.95 * wall <= wall <= b.ba <= 1.05 * wall
    assert b.ab >= lattice_max(v, f, vs, fs) and b.ab == pytest.approx(DEPTH, rel=0.02)
    assert b.lower[1] <= wall <= b.ba


def collapsed(n):
    """A torus of n cells a side and its quadric collapse at 0.4 of an edge."""
    v, f = torus(n)
    e = np.linalg.norm(v[f[:, 1]] - v[f[:, 0]], axis=1).mean()
    tol = 0.4 * e
    vs, fs, qi = simplify_qem(v, f, SimplifySettings(max_cost=(1.25 * tol) ** 2, max_dist=0.7 * tol))
    assert repair.check_mesh(vs, fs).ok and len(fs) < 0.6 * len(f)
    return v, f, vs, fs, qi["vertex_map"], tol


@pytest.fixture(scope="module")
def collapse():
    """About 9 k raw faces."""
    return collapsed(28)


@pytest.fixture(scope="module")
def small():
    """About 1 k raw faces (for the numpy twins)."""
    return collapsed(10)


def test_the_bound_is_over_a_dense_lattice_both_ways(collapse):
    v, f, vs, fs, vmap, tol = collapse
    grid = TriangleGrid(v, f)
    d_raw, _, d_pts = repair._measure(v, f, vs, fs, grid)
    b = Bd.hausdorff_bounds(v, f, vs, fs, vmap=vmap, floor=(d_raw.max(), d_pts.max()), eps=0.02 * tol,
                            grid_raw=grid)
    lab, lba = lattice_max(v, f, vs, fs, n=8, rand=20), lattice_max(vs, fs, v, f, n=24, rand=100)
    assert lab <= b.ab <= 1.1 * lab + 0.02 * tol and lba <= b.ba <= 1.1 * lba + 0.02 * tol
    assert b.lower[0] <= lab * (1 + 1e-12) and b.lower[1] <= lba * (1 + 1e-12)
    # the slack: SLACK_REL of the extent, over the largest per-face bound
    assert b.slack == Bd.SLACK_REL * max(float(np.ptp(v, axis=0).max()), float(np.ptp(vs, axis=0).max())) > 0
    assert (b.ab, b.ba) == (b.raw_faces.max() + b.slack, b.simp_faces.max() + b.slack)
    # most faces are settled by coverage; the per-face bounds hold per face too
    assert b.covered_raw > 0.8 * len(f) and b.covered_simp > 0.8 * len(fs)
    worst = np.argsort(-b.simp_faces)[:20]
    for T in worst:
        assert lattice_max(vs, fs[T:T + 1], v, f, n=30, rand=0) <= b.simp_faces[T] + b.slack


def test_kernels_equal_their_twins(small):
    v, f, vs, fs, vmap, tol = small
    vmap = np.asarray(vmap, np.int64)
    sl = 1e-9 * float(np.ptp(v, axis=0).max())
    ids = np.arange(len(vs))
    (vr, fr), (vb, fb) = valley()          # coverage fails on the box's faces over the notch
    vm = Bd.nearest_vertex_map(vr, vb)
    fails = 0
    for args in ((vs, fs, fs, v, f, vmap), (v, f, vmap[f], vs, fs, ids), (vb, fb, fb, vr, fr, vm)):
        ub, ok = Bd.cover_bounds(*args, margin=sl)
        ub2, ok2 = Bd.cover_bounds_np(*args, margin=sl)
        assert np.array_equal(ok, ok2) and (args[0] is vb or 0.5 * len(ok) < ok.sum())
        fails += int((~ok).sum())
        np.testing.assert_allclose(ub[ok], ub2[ok], rtol=1e-12, atol=1e-15)
        assert np.all(np.isinf(ub[~ok])) and np.all(np.isinf(ub2[~ok]))
    assert fails > 0
    g = TriangleGrid(v, f)
    sel = fs[::5]
    for stop in (0.0, 0.5 * tol):
        u1, c1 = Bd.convex_bounds(vs, sel, g, stop=stop, eps=0.05 * tol, reach=tol, maxdepth=2)
        u2, c2 = Bd.convex_bounds_np(vs, sel, g, stop=stop, eps=0.05 * tol, reach=tol, maxdepth=2)
        assert np.array_equal(c1, c2) and c1.max() > 1
        np.testing.assert_allclose(u1, u2, rtol=1e-12)
    b1 = Bd.hausdorff_bounds((vv := v), f, vs, fs, vmap=vmap, eps=0.02 * tol)
    b2 = Bd.hausdorff_bounds_np(vv, f, vs, fs, vmap=vmap, eps=0.02 * tol)
    assert (b1.covered_raw, b1.covered_simp, b1.parts) == (b2.covered_raw, b2.covered_simp, b2.parts)
    np.testing.assert_allclose([b1.ab, b1.ba], [b2.ab, b2.ba], rtol=1e-12)


def test_patch_faces_lists_each_face_once_per_group(collapse):
    v, f, vs, fs, vmap, _ = collapse
    start, items = Bd.patch_faces(f, vmap, len(vs))
    want = {}
    for t, row in enumerate(np.asarray(vmap)[f]):
        for g in set(row.tolist()):
            want.setdefault(g, []).append(t)
    for g in range(len(vs)):
        assert items[start[g]:start[g + 1]].tolist() == want.get(g, [])


def test_bad_arguments_are_refused(collapse):
    v, f, vs, fs, vmap, _ = collapse
    for eps in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="eps"):
            Bd.hausdorff_bounds(v, f, vs, fs, vmap=vmap, eps=eps)


def test_acceptance_refuses_what_only_the_samples_pass(collapse):
    """The torus's collapse at a tolerance between its sampled maximum (both ways) and a
    dense lattice's: the default acceptance (main's: the samples) passes it and computes no
    bound; with certify the certified bound refuses it, and accepts it at a tolerance over
    the bound."""
    v, f, vs, fs, vmap, _ = collapse
    d_raw, _, d_pts = repair._measure(v, f, vs, fs, TriangleGrid(v, f))
    sampled = max(d_raw.max(), d_pts.max())
    true = max(lattice_max(v, f, vs, fs, n=8, rand=20), lattice_max(vs, fs, v, f, n=24, rand=100))
    assert true > 1.02 * sampled
    tol = 0.5 * (sampled + true)

    def judge(bound, certify):
        info = {"engine": "qem", "passes": 0, "targets": [], "faces": [], "hausdorff": [], "simplified": False,
                "simplify_s": [], "measure_s": []}
        _, _, _, ab, ba = repair._judge(info, 0, v, f, vs, fs, [], 0.0, bound, vmap, certify=certify)
        return info, max(ab, ba)
    info, s = judge(tol, False)
    assert s <= tol and info["simplified"] and info["bound"] is None and "hausdorff_bound" not in info
    info, s = judge(tol, True)
    assert s <= tol and not info["simplified"] and max(info["hausdorff_bound"][0]) > tol
    info, _ = judge(1.01 * max(info["hausdorff_bound"][0]), True)
    assert info["simplified"] and info["check"].ok


def voxel_surface(occ, h, lo):
    """The closed, outward-wound boundary of the occupied voxels occ (nx, ny, nz) bool of
    side h from the corner lo: (V, 3) float64, (F, 3) int32, each square face cut in two."""
    P = np.pad(occ, 1)
    ids: dict = {}
    f = []
    for axis in range(3):
        u, w = (axis + 1) % 3, (axis + 2) % 3
        for sgn in (1, -1):
            nb = np.roll(P, -sgn, axis=axis)[1:-1, 1:-1, 1:-1]
            for c in zip(*np.nonzero(occ & ~nb)):
                base = list(c)
                base[axis] += sgn > 0
                q = []
                for du, dw in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    p = list(base)
                    p[u] += du
                    p[w] += dw
                    q.append(ids.setdefault(tuple(int(x) for x in p), len(ids)))
                if sgn < 0:
                    q = q[::-1]
                f += [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
    v = np.array(sorted(ids, key=ids.get), np.float64) * h + lo
    f = np.array(f, np.int32)
    if repair.signed_volume(v, f) < 0:
        f = np.ascontiguousarray(f[:, ::-1])
    return v, f


def shaft():
    """(raw: a 20^3 voxel box [-1, 1]^3 with a 0.3 x 0.3 shaft 1.8 deep in its top face,
    candidate: the plain 12-face box, vmap): the shaft and everything under the top plane
    collapsed into one bottom corner, so the top faces' patches hold the shaft's walls,
    whose projections only the boundary-clearance test keeps from passing as coverage."""
    n = 20
    x = (np.arange(n) + 0.5) * (2.0 / n) - 1.0
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    occ = ~((X > 0.4) & (X < 0.7) & (Y > -0.7) & (Y < -0.4) & (Z > -0.8))
    v, f = voxel_surface(occ, 2.0 / n, -1.0)
    vs, fs = prism([(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)], length=2.0)
    vs = vs - np.array([0.0, 0.0, 1.0])
    vmap = Bd.nearest_vertex_map(v, vs)
    e = 1e-9
    in_shaft = (v[:, 0] > 0.4 - e) & (v[:, 0] < 0.7 + e) & (v[:, 1] > -0.7 - e) & (v[:, 1] < -0.4 + e)
    vmap[in_shaft | (v[:, 2] < 1.0 - e)] = int(np.flatnonzero(vs[:, 2] < 0.0)[0])
    return v, f, vs, fs, vmap


def test_the_shaft_under_a_face_is_not_covered_over():
    """The box's top faces over the shaft: every covered face's bound + slack is at least
    that face's lattice maximum (kernel and numpy twin), and the whole bound at least the
    lattice's (0.140; a cover without the boundary-clearance test reads 0.088)."""
    v, f, vs, fs, vmap = shaft()
    assert repair.check_mesh(v, f).ok and repair.check_mesh(vs, fs).ok
    sl = Bd.SLACK_REL * 2.0
    top = np.flatnonzero(vs[fs].mean(axis=1)[:, 2] > 0.99)
    assert len(top) == 2
    want = {}
    for cb in (Bd.cover_bounds, Bd.cover_bounds_np):
        ub, ok = cb(vs, fs, fs, v, f, vmap, margin=sl)
        for T in np.flatnonzero(ok):
            if T not in want:
                want[T] = lattice_max(vs, fs[T:T + 1], v, f, n=100 if T in top else 20, rand=0)
            assert ub[T] + sl >= want[T]
    b = Bd.hausdorff_bounds(v, f, vs, fs, vmap=vmap, eps=1e-3)
    lba = lattice_max(vs, fs[top], v, f, n=100, rand=0)
    assert lba > 0.13 and b.ba >= lba


def hole(small):
    """The torus's collapse with the fan of one raw vertex removed: a face of the candidate
    whose patch held the fan (and, whole, was covered), the vertex, and the open raw faces."""
    v, f, vs, fs, vmap, tol = small
    vmap = np.asarray(vmap, np.int64)
    ub, ok = Bd.cover_bounds(vs, fs, fs, v, f, vmap, margin=1e-9)
    for T in np.flatnonzero(ok):
        G = set(fs[T].tolist())
        a, b, c = vs[fs[T]]
        m = np.linalg.pinv(np.stack([b - a, c - a], axis=1))          # (2, 3): in-plane coordinates
        for i in np.flatnonzero(np.isin(vmap, fs[T])):
            ring = np.unique(f[(f == i).any(axis=1)])
            uv = (v[ring] - a) @ m.T
            # the whole fan collapsed into T's corners, the vertex projecting inside T: the hole over T
            if all(vmap[j] in G for j in ring) and (uv[ring == i] > 0.02).all() and (uv[ring == i].sum() < 0.98):
                return T, i, f[~(f == i).any(axis=1)]
    raise AssertionError("no raw vertex whose ring lies in one face's groups")


def test_a_hole_in_the_raw_mesh_sends_its_faces_to_the_fallback(small):
    """A raw vertex's fan removed (the raw mesh open): the faces whose patch touches the
    hole are not covered (kernel and twin), and the bound stays over the lattice, on that
    face and on the whole; open_groups names exactly the hole's rim."""
    v, f, vs, fs, vmap, tol = small
    vmap = np.asarray(vmap, np.int64)
    T, i, fo = hole(small)
    assert repair.check_mesh(v, fo).boundary_edges > 0
    rim = np.setdiff1d(np.unique(f[(f == i).any(axis=1)]), [i])      # the removed vertex's neighbours
    bad = Bd.open_groups(fo, vmap, len(vs))
    assert set(np.flatnonzero(bad)) == set(vmap[rim].tolist()) and bad.sum() <= 3
    assert not Bd.open_groups(f, vmap, len(vs)).any()
    for cb in (Bd.cover_bounds, Bd.cover_bounds_np):
        ub, ok = cb(vs, fs[T:T + 1], fs[T:T + 1], v, fo, vmap, margin=1e-9)
        assert not ok[0] and np.isinf(ub[0])
    d_raw, _, d_pts = repair._measure(v, fo, vs, fs, TriangleGrid(v, fo))
    b = Bd.hausdorff_bounds(v, fo, vs, fs, vmap=vmap, floor=(d_raw.max(), d_pts.max()), eps=0.02 * tol)
    lt = lattice_max(vs, fs[T:T + 1], v, fo, n=60, rand=0)
    assert b.simp_faces[T] + b.slack >= lt and b.ba >= lt
    assert b.ba >= lattice_max(vs, fs, v, fo, n=12, rand=50)


def test_ring_groups_on_an_open_mesh_marks_the_missing_neighbour(small):
    """ring_groups: on the closed mesh, each face's opposite vertices; with faces removed,
    -1 across each open edge (no crash past the end of the sorted keys, no wrong vertex)."""
    v, f, vs, fs, vmap, tol = small
    f = np.asarray(f, np.int64)
    ident = np.arange(len(v))
    g = Bd.ring_groups(f, ident, np.arange(len(f)))
    for t in range(0, len(f), 37):
        for k in range(3):
            a, b = f[t, k], f[t, (k + 1) % 3]
            s = np.flatnonzero(((f == b) & (np.roll(f, -1, axis=1) == a)).any(axis=1))
            assert len(s) == 1 and g[t, 3 + k] == np.setdiff1d(f[s[0]], [a, b])[0]
    # drop the face holding the largest key (b -> a with the largest b), and one more
    key = f * len(v) + np.roll(f, -1, axis=1)
    drop = [int(np.argmax(key.max(axis=1))), 5]
    fo = np.delete(f, drop, axis=0)
    go = Bd.ring_groups(fo, ident, np.arange(len(fo)))
    for t in range(len(fo)):
        for k in range(3):
            a, b = fo[t, k], fo[t, (k + 1) % 3]
            has = ((fo == b) & (np.roll(fo, -1, axis=1) == a)).any(axis=1).any()
            assert (go[t, 3 + k] >= 0) == has
    assert (go[:, 3:] == -1).sum() == 6
