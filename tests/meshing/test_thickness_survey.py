"""The wall-thickness survey (printprep.thickness_survey): the grid ray caster against its
numpy twin and against Embree, oracle solids of known wall thickness, a thin fin that a
sample misses but the survey finds, and the survey against the exact report on a real mesh,
within its stated bound."""
import numpy as np
import pytest

from qjulia.meshing import distance as D
from qjulia.meshing import printprep
from qjulia.meshing.extract import mesh_dense
from qjulia.meshing.pipeline import mesh
from conftest import example_scene


def sdf_mesh(fn, half=1.5, n=60, scale=1.0):
    """Marching cubes of an SDF sampled on a cube of half-size half, scaled by scale:
    (v (V, 3) float64, f (F, 3) int32)."""
    x = np.linspace(-half, half, n + 1)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    v, f = mesh_dense(fn(X, Y, Z).astype(np.float32))
    return (v * (2 * half / n) - half) * scale, np.ascontiguousarray(f, np.int32)


def box(X, Y, Z, cx, cy, cz, hx, hy, hz):
    """Signed distance (outside exact, inside the largest face distance) of an axis box."""
    q = [np.abs(X - cx) - hx, np.abs(Y - cy) - hy, np.abs(Z - cz) - hz]
    out = np.sqrt(sum(np.maximum(x, 0) ** 2 for x in q))
    return out + np.minimum(np.maximum(q[0], np.maximum(q[1], q[2])), 0)


def pipe(R, w, H):
    """A pipe: wall w between radii R - w and R, height H (mm)."""
    return lambda X, Y, Z: np.maximum(np.abs(np.sqrt(X * X + Y * Y) - (R - 0.5 * w)) - 0.5 * w, np.abs(Z) - 0.5 * H)


FIELDS = ("min_mm", "p1_mm", "p5_mm")


def exact_report(v, f, limit=None):
    """Today's exact report: Embree's chord at every vertex."""
    return printprep.thickness_report(printprep.wall_thickness(v, f), printprep.vertex_areas(v, f), limit=limit)


# ----------------------------------------------------------------------------
# the kernels

@pytest.fixture(scope="module")
def ring():
    """A torus tube (R 0.9, r 0.3) in marching cubes: (v, f, normals)."""
    v, f = sdf_mesh(lambda X, Y, Z: np.sqrt((np.sqrt(X * X + Y * Y) - 0.9) ** 2 + Z * Z) - 0.3, n=40)
    return v, f, printprep.vertex_normals(v, f)


@pytest.mark.parametrize("smax,tries", [(np.inf, 0), (np.inf, 4), (0.35, 4)])
def test_grid_casts_equal_the_numpy_twin(ring, smax, tries):
    """Rays from random points inside the tube in random directions, and the chords of
    the first vertices (grazing rule on): the grid walk equals every-ray-against-every-
    triangle, hit for hit, and caps at smax."""
    v, f, n = ring
    rng = np.random.default_rng(1)
    ang = rng.uniform(0, 2 * np.pi, 150)
    org = np.stack([0.9 * np.cos(ang), 0.9 * np.sin(ang), np.zeros_like(ang)], 1) + rng.normal(0, 0.08, (150, 3))
    d = rng.normal(size=(150, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    eps = 1e-5 * float(np.ptp(v, axis=0).max())
    org = np.concatenate([org, v[:100] - eps * n[:100]])
    d = np.concatenate([d, -n[:100]])
    kw = dict(smax=smax, graze_cos=printprep.GRAZE_COS, tries=tries, eps=eps)
    got = D.ChordGrid(v, f).exits(org, d, **kw)
    want = D.ray_exits_np(org, d, v, f, **kw)
    assert np.isfinite(want).sum() > (150 if np.isinf(smax) else 30)
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    fin = np.isfinite(want)
    assert np.allclose(got[fin], want[fin], rtol=1e-12, atol=1e-12)
    assert (got[fin] <= smax).all()
    if np.isfinite(smax):   # some rays were cut short by the cap
        assert (D.ray_exits_np(org, d, v, f, **{**kw, "smax": np.inf}) > smax).any()


def test_chords_cast_a_chunk_at_a_time_are_the_same(ring, monkeypatch):
    """chord_lengths makes its rays CHORD_CHUNK at a time: chunks of 7 (a short last one)
    give the same chords as one chunk, for every vertex, for indices and for a mask."""
    v, f, n = ring
    at = np.arange(3, v.shape[0], 5)
    mask = np.zeros(v.shape[0], bool)
    mask[at] = True
    whole = printprep.chord_lengths(v, f, n)
    monkeypatch.setattr(printprep, "CHORD_CHUNK", 7)
    assert v.shape[0] % 7 and at.size % 7
    assert np.array_equal(printprep.chord_lengths(v, f, n), whole)
    assert np.array_equal(printprep.chord_lengths(v, f, n, at=at), whole[at])
    upto = float(np.median(whole[at]))   # a cap that cuts some chords and not others
    capped = np.where(whole[at] < upto, whole[at], np.inf)
    assert np.isfinite(capped).any() and np.isinf(capped).any()
    assert np.array_equal(printprep.chord_lengths(v, f, n, at=mask, upto=upto), capped)
    with pytest.raises(ValueError, match="mask"):
        printprep.chord_lengths(v, f, n, at=mask[:-1])


def test_float32_planes_never_pass_over_a_nearer_hit():
    """The walk's plane pre-test uses float32 planes widened by their reach. Two parallel
    squares 1e-5 apart 1000 above the grid's lo, the farther one first in the cell's list: once the ray
    has its hit on it, the nearer one's float32 plane (its offset rounded by ~2e-5, beyond
    the farther square) would put the segment clear of it without the reach. The nearer
    hit is the one found, as every-ray-against-every-triangle finds it."""
    z_far, z_near = 1000.00005, 1000.00004
    assert abs(float(np.float32(z_near)) - z_near) > z_far - z_near   # the rounding crosses the farther plane
    sq = np.array([[-5.0, -5.0, 0.0], [5.0, -5.0, 0.0], [5.0, 5.0, 0.0], [-5.0, 5.0, 0.0]])
    # (a third small square at z = 0: the planes' origin, the grid's lo, 1000 below the pair)
    v = np.concatenate([sq + [0, 0, z_far], sq + [0, 0, z_near], 0.1 * sq])
    f = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7], [8, 9, 10], [8, 10, 11]], np.int32)
    g = D.ChordGrid(v, f, cell=20.0)
    assert g.lo[2] == 0.0
    assert g.reach > 0.0
    org = np.array([[0.3, -0.2, 999.0], [-1.0, 2.0, 999.5]])
    d = np.tile([0.0, 0.0, 1.0], (2, 1))
    want = D.ray_exits_np(org, d, v, f)
    assert np.allclose(want, z_near - org[:, 2], rtol=0, atol=1e-9)
    assert np.array_equal(g.exits(org, d), want)


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_grid_cells_equal_their_twin_for_any_slabs(ring, threads, monkeypatch):
    """ChordGrid's cell lists (built in slabs of the first axis, one task per thread) equal
    bin_triangles_np's, cell for cell in triangle order, for 1, 2 and 3 slabs, on a grid fine
    enough that triangles straddle the slab cuts; its planes, reach and spheres are the
    single kernels' (_planes, _spheres)."""
    v, f, _ = ring
    import qjulia.fractal.packets as P
    monkeypatch.setattr(P, "get_num_threads", lambda: threads)
    g = D.ChordGrid(v, f, cell=0.05)
    cut = D.slab_cuts(g.v, g.f, g.lo, g.h, g.n, threads)
    assert cut[0] == 0 and cut[-1] == g.n[0] and (np.diff(cut) >= 0).all()
    if threads > 1:
        assert 0 < cut[1] < g.n[0]     # a real cut, through the ring
    start, items = D.bin_triangles_np(g.v, g.f, g.lo, g.h, g.n)
    assert np.array_equal(g.start, start) and np.array_equal(g.items, items)
    assert (np.diff(g.start) > 1).any()          # triangles share cells
    assert g.start.dtype == np.int32
    pl = np.empty((f.shape[0], 4), np.float32)
    sph = np.empty((f.shape[0], 4), np.float32)
    assert D._planes(g.v, g.f, g.lo, D.PLANE_CAP * g.h, pl) == g.reach
    D._spheres(g.v, g.f, sph)
    assert np.array_equal(pl, g.planes) and np.array_equal(sph, g.spheres)


def test_grid_starts_widen_past_int32_pairs(ring, monkeypatch):
    """Past START32_PAIRS (cell, triangle) pairs the cell starts are int64: the same cell lists
    (bin_triangles_np's) and the same chords as the int32 grid's."""
    v, f, n = ring
    small = D.ChordGrid(v, f, cell=0.05)
    monkeypatch.setattr(D, "START32_PAIRS", int(small.items.size) - 1)
    wide = D.ChordGrid(v, f, cell=0.05)
    assert wide.start.dtype == np.int64 and np.array_equal(wide.start, small.start)
    assert np.array_equal(wide.items, small.items)
    org, d = v - 1e-5 * n, -n
    assert np.array_equal(wide.exits(org, d, tries=4, graze_cos=1e-3, eps=1e-5), small.exits(org, d, tries=4, graze_cos=1e-3, eps=1e-5))


def test_slab_cuts_balance_the_triangles():
    """slab_cuts splits the first axis where the triangles' first corners divide evenly:
    half of the triangles on each side for two slabs of a mesh crowded at one end."""
    v = np.concatenate([np.c_[np.linspace(0, 1, 900), np.zeros(900), np.zeros(900)],
                        np.c_[np.linspace(9, 10, 100), np.zeros(100), np.zeros(100)]])
    f = np.c_[np.arange(1000), np.arange(1000), np.arange(1000)].astype(np.int32)
    n = np.array([100, 1, 1])
    cut = D.slab_cuts(v, f, np.zeros(3), 0.1, n, 2)
    share = (np.floor(v[f[::16, 0], 0] / 0.1) < cut[1]).mean()
    assert cut[0] == 0 and cut[2] == 100 and 0.45 <= share <= 0.55 and cut[1] < 10


def test_float32_planes_equal_their_twin_far_from_the_origin(ring):
    """_planes on the ring turned and moved 1e3 away (normals whose rounding matters) equals
    planes_np, plane for plane and reach; a sliver gets no plane and leaves the reach as it
    was; the walk still equals every-ray-against-every-triangle there."""
    v, f, n = ring
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th) * 0.6, np.cos(th) * 0.6, 0.8],
                    [-np.sin(th) * 0.8, -np.cos(th) * 0.8, 0.6]])
    vm = v @ rot.T + [1234.5, -987.25, 1500.125]
    g = D.ChordGrid(vm, f)
    want, reach = D.planes_np(vm, f, g.lo, D.PLANE_CAP * g.h)
    assert np.array_equal(g.planes, want) and g.reach == reach
    assert 1e-8 < g.reach < 1e-3 * g.h
    a, b = np.array([1234.0, -987.0, 1500.0]), np.array([1235.3, -985.7, 1501.9])
    c = (a + b) / 2
    c[0] = np.nextafter(c[0], np.inf)   # collinear but for one ulp: a normal of rounding noise
    sl = np.concatenate([vm, [a, b, c]])
    fs = np.concatenate([f, [[vm.shape[0], vm.shape[0] + 1, vm.shape[0] + 2]]]).astype(np.int32)
    gs = D.ChordGrid(sl, fs, cell=g.h)
    p2, r2 = D.planes_np(sl, fs, gs.lo, D.PLANE_CAP * gs.h)
    assert np.array_equal(gs.planes, p2) and gs.reach == r2
    assert D.planes_np(sl[-3:], fs[-1:] - vm.shape[0], gs.lo, np.inf)[1] > 2 * D.PLANE_CAP * gs.h
    assert not gs.planes[-1].any() and gs.reach <= 1.5 * g.reach
    eps = 1e-5 * float(np.ptp(vm, axis=0).max())
    nm = n @ rot.T
    kw = dict(graze_cos=printprep.GRAZE_COS, tries=4, eps=eps)
    got = g.exits(vm[:300] - eps * nm[:300], -nm[:300], **kw)
    want = D.ray_exits_np(vm[:300] - eps * nm[:300], -nm[:300], vm, f, **kw)
    fin = np.isfinite(want)
    assert fin.sum() > 250 and np.array_equal(np.isfinite(got), fin)
    assert np.allclose(got[fin], want[fin], rtol=1e-12, atol=1e-12)   # (the twins' rounding differs by an ulp)


def test_grid_casts_agree_at_any_cell_size(ring):
    """The walk visits every cell the ray crosses: the cell size changes nothing."""
    v, f, n = ring
    eps = 1e-5 * float(np.ptp(v, axis=0).max())
    kw = dict(graze_cos=printprep.GRAZE_COS, tries=4, eps=eps)
    a = D.ChordGrid(v, f, cell=0.01).exits(v - eps * n, -n, **kw)
    b = D.ChordGrid(v, f, cell=1.0).exits(v - eps * n, -n, **kw)
    assert np.allclose(a, b, rtol=1e-12, atol=1e-12)


def test_vertex_frames_equal_the_numpy_twins(ring):
    v, f, _ = ring
    n, a = D.vertex_frames(v, f)
    assert np.allclose(n, printprep.vertex_normals(v, f), rtol=0, atol=1e-14)
    assert np.allclose(a, printprep.vertex_areas(v, f), rtol=1e-14, atol=0)


def test_chords_equal_embree_and_cap_at_upto(ring):
    """chord_lengths is wall_thickness (Embree, float32) up to float32 rounding; capped at
    upto it is the same chord below upto and inf at or above."""
    v, f, n = ring
    full = printprep.chord_lengths(v, f, n)
    emb = printprep.wall_thickness(v, f, n)
    assert np.allclose(full, emb, rtol=1e-4, atol=1e-5)
    upto = float(np.quantile(full, 0.3))
    cut = printprep.chord_lengths(v, f, n, upto=upto)
    short = full < upto
    assert 0.05 < short.mean() < 0.95
    assert np.array_equal(cut[short], full[short]) and np.isinf(cut[~short]).all()


def test_the_sample_is_measured_up_to_the_top_of_the_median_range():
    """The sample's chords, each walk stopped at a cap that doubles until half the draws
    and eps more are measured: the shortest need of them equal the full chords (sorted,
    repeats and all), the rest are no shorter. The ring at 20x its size has chords of
    about 12 mm, over the first cap (2 SURVEY_CAP 0.4 mm), so it is cast again."""
    v, f = sdf_mesh(lambda X, Y, Z: np.sqrt((np.sqrt(X * X + Y * Y) - 0.9) ** 2 + Z * Z) - 0.3, n=40, scale=20.0)
    n, a = D.vertex_frames(v, f)
    grid = D.ChordGrid(v, f)
    idx = np.random.default_rng(2).choice(v.shape[0], size=400, p=a / a.sum())
    full = np.sort(printprep.chord_lengths(v, f, n, at=idx, grid=grid))
    need = 230
    assert full[need - 1] > 2 * printprep.SURVEY_CAP * 0.4       # past the first cap
    ts, rays = printprep._sample_chords(v, f, n, idx, grid, need, 2.0 * float(np.linalg.norm(np.ptp(v, axis=0))) + 1)
    assert np.array_equal(ts[:need], full[:need])
    assert (ts[need:] >= full[need - 1]).all() and ts.shape == full.shape
    assert np.unique(idx).size < rays < 2 * idx.size                 # distinct draws, some cast twice


def test_column_bounds_and_norms_equal_numpy():
    """bounds / extent / row_norms: numpy's axis reductions, column by column."""
    from qjulia.meshing import arrays as A
    a = np.random.default_rng(5).normal(size=(1000, 3)) * [1.0, 30.0, 1e-3]
    lo, hi = A.bounds(a)
    assert np.array_equal(lo, a.min(axis=0)) and np.array_equal(hi, a.max(axis=0))
    assert np.array_equal(A.extent(a), np.ptp(a, axis=0))
    assert np.array_equal(A.row_norms(a), np.sqrt((a * a).sum(axis=1)))
    assert np.isnan(A.bounds(np.array([[0.0, np.nan, 1.0]]))[0][1])


# ----------------------------------------------------------------------------
# oracles: known walls

def survey(v, f, **kw):
    """The survey forced on a small mesh (above=0)."""
    return printprep.thickness_survey(v, f, above=0, **kw)


def test_survey_of_a_slab():
    """A plate 3 mm thick, 60 x 60 mm (the rims a few per cent of the area): the
    percentiles are its thickness, the thin shares empty, the sampled median too."""
    v, f = sdf_mesh(lambda X, Y, Z: box(X, Y, Z, 0, 0, 0, 1.0, 1.0, 0.05), half=1.1, n=88, scale=30.0)
    rep, t = survey(v, f, limit=2.0)
    assert rep["method"] == "survey" and rep["sample"] == printprep.SURVEY_SAMPLE
    assert rep["p5_mm"] == pytest.approx(3.0, rel=1e-3) and rep["median_mm"] == pytest.approx(3.0, rel=1e-3)
    assert rep["below_limit"] < 0.01 and rep["below_mm"]["fdm_0.4"] < 0.005
    assert rep["range_mm"]["median_mm"][0] <= rep["median_mm"] <= rep["range_mm"]["median_mm"][1]
    ex = exact_report(v, f, limit=2.0)
    for k in FIELDS:
        assert rep[k] == pytest.approx(ex[k], rel=1e-4), k
    assert rep["below_limit"] == pytest.approx(ex["below_limit"], abs=1e-6)


def test_survey_of_a_pipe():
    """A pipe of wall 0.3 mm (radius 12 mm, height 24 mm): the 5th percentile and the
    median are the wall, half the area or more is under the 0.4 mm nozzle and counted
    exactly, so the median is exact too."""
    v, f = sdf_mesh(pipe(1.0, 0.025, 2.0), half=1.2, n=192, scale=12.0)
    rep, t = survey(v, f, sample=2000)
    assert rep["p5_mm"] == pytest.approx(0.3, rel=0.02) and rep["median_mm"] == pytest.approx(0.3, rel=0.02)
    assert rep["below_mm"]["fdm_0.4"] > 0.9 and rep["exact_share"] > 0.9
    assert rep["range_mm"]["median_mm"] == [rep["median_mm"], rep["median_mm"]]
    ex = exact_report(v, f)
    for k in (*FIELDS, "median_mm"):
        assert rep[k] == pytest.approx(ex[k], rel=1e-4), k


def test_a_thin_fin_the_sample_misses_is_found():
    """A ball (radius 12 mm) with one fin 0.9 mm thick, under 1 % of the surface: a
    sample of 60 full chords misses it (the sample's thinnest chord is the ball's), yet the
    survey's minimum and its share under 2 mm are the fin's, as in the exact report."""
    ball = lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - 1.0  # noqa: E731
    fin = lambda X, Y, Z: box(X, Y, Z, 0, 0, 1.1, 0.0375, 0.1, 0.15)  # noqa: E731
    v, f = sdf_mesh(lambda X, Y, Z: np.minimum(ball(X, Y, Z), fin(X, Y, Z)), half=1.35, n=108, scale=12.0)
    rep, t = survey(v, f, sample=60, limit=2.0)
    ex = exact_report(v, f, limit=2.0)
    assert 0.0 < ex["below_limit"] < 0.01                      # the fin: a small share of the area
    assert rep["sample_min_mm"] > 10.0                          # the sample saw only the ball
    assert rep["min_mm"] < 1.0 and rep["min_mm"] == pytest.approx(ex["min_mm"], rel=1e-4)
    assert rep["below_limit"] == pytest.approx(ex["below_limit"], rel=1e-6)
    sides = (v[:, 2] > 12.5) & (v[:, 2] < 14.5)                 # the fin's sides, over the ball
    assert sides.sum() > 50 and np.isfinite(t[sides]).all() and (t[sides] < 2.5).all()
    # against the report of every chord in full (the same caster, the same areas): bit for bit
    full = printprep.thickness_report(printprep.chord_lengths(v, f), D.vertex_frames(v, f)[1], limit=2.0)
    for k in ("min_mm", "min_at", "below_mm", "below_limit"):   # (p1, p5 here past T: sampled)
        assert rep[k] == full[k], k


def test_the_threshold_doubles_until_the_5th_percentile_is_measured():
    """Started at 0.4 mm on a ball 2.4 mm across (no chord is that short), the survey doubles
    its threshold and casts again until the 5th percentile is under it: the percentiles
    are still the exact report's."""
    v, f = sdf_mesh(lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - 1.0, n=40, scale=1.2)
    rep, t = survey(v, f, threshold_mm=0.4, sample=500)
    assert rep["exact_below_mm"] >= 0.4 * 2 ** 3 and rep["exact_share"] >= 0.05
    assert rep["rays"] > v.shape[0] + 500 and rep["range_mm"]["p5_mm"] == [rep["p5_mm"]] * 2
    ex = exact_report(v, f)
    for k in FIELDS:
        assert rep[k] == pytest.approx(ex[k], rel=1e-4), k
    # a thin fin under the start: the minimum at once, the 5th percentile only after doubling
    v, f = sdf_mesh(lambda X, Y, Z: np.minimum(np.sqrt(X * X + Y * Y + Z * Z) - 1.0,
                                               box(X, Y, Z, 0, 0, 1.1, 0.0375, 0.1, 0.15)), half=1.35, n=108, scale=1.2)
    rep, t = survey(v, f, threshold_mm=0.4, sample=500)
    ex = exact_report(v, f)
    assert ex["min_mm"] < 0.4 < ex["p5_mm"] and rep["exact_below_mm"] > 0.4
    assert rep["range_mm"]["p5_mm"] == [rep["p5_mm"]] * 2
    for k in FIELDS:
        assert rep[k] == pytest.approx(ex[k], rel=1e-4), k


def test_a_chunky_print_samples_its_percentiles_but_not_its_minimum():
    """Balls 40 mm across, no chord anywhere near the printer limits. Plain: past the cap
    (SURVEY_CAP times 0.4 mm) the threshold doubles on until the thinnest chord is
    measured, exact. With a knob 4 mm across (under 1 % of the surface): its chords are
    measured, the minimum exact, and p1, p5 and the median, past the threshold (at the cap
    or, for the knob's minimum, one doubling over it), come from the sample, each inside
    its stated range."""
    cap = printprep.SURVEY_CAP * 0.4
    ball = lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - 1.0  # noqa: E731
    v, f = sdf_mesh(ball, n=40, scale=20.0)
    rep, _ = survey(v, f, sample=2000)
    assert rep["exact_below_mm"] > cap and rep["min_mm"] == pytest.approx(exact_report(v, f)["min_mm"], rel=1e-4)
    knob = lambda X, Y, Z: np.maximum(np.sqrt(X * X + Y * Y) - 0.1, np.abs(Z - 1.025) - 0.075)  # noqa: E731
    v, f = sdf_mesh(lambda X, Y, Z: np.minimum(ball(X, Y, Z), knob(X, Y, Z)), n=64, scale=20.0)
    rep, t = survey(v, f, sample=2000)
    ex = exact_report(v, f)
    T = rep["exact_below_mm"]
    assert cap <= T < 10.0 and 0 < rep["exact_share"] < 0.01
    assert rep["min_mm"] == pytest.approx(ex["min_mm"], rel=1e-4) and rep["min_mm"] < T
    assert rep["below_mm"] == pytest.approx(ex["below_mm"], abs=1e-9)
    for k in ("p1_mm", "p5_mm", "median_mm"):
        lo, hi = rep["range_mm"][k]
        assert T <= lo < hi < np.inf and lo * (1 - 1e-4) <= ex[k] <= hi * (1 + 1e-4), k


# ----------------------------------------------------------------------------
# a real mesh

@pytest.fixture(scope="module")
def basilica():
    """basilica at 30 mm, resolution 96, the default (simplified) job."""
    return mesh(example_scene("basilica", 96, size_mm=30.0, min_thickness_mm=0.0))


def test_the_survey_equals_the_exact_report_on_a_real_mesh(basilica):
    """The survey of the written (simplified) mesh against today's exact report (Embree at
    every vertex): min, p1, p5 and the thin shares the same up to float32 rounding, the
    exact median inside the stated median range."""
    res = basilica
    assert res.stats["simplified"] and res.stats["faces"] == res.faces.shape[0] < res.stats["faces_raw"]
    v, f = res.vertices, res.faces
    rep, _ = survey(v, f, limit=0.8)
    ex = exact_report(v, f, limit=0.8)
    for k in FIELDS:
        assert rep[k] == pytest.approx(ex[k], rel=1e-4), k
    for k, x in ex["below_mm"].items():
        assert rep["below_mm"][k] == pytest.approx(x, rel=1e-3, abs=1e-6), k
    assert rep["below_limit"] == pytest.approx(ex["below_limit"], rel=1e-3, abs=1e-6)
    lo, hi = rep["range_mm"]["median_mm"]
    assert lo <= ex["median_mm"] <= hi and hi - lo < 0.5 * ex["median_mm"]
    assert rep["cdf_error"] == pytest.approx(printprep.dkw_epsilon(printprep.SURVEY_SAMPLE, printprep.SURVEY_ALPHA))
    assert rep["confidence"] == 1 - printprep.SURVEY_ALPHA


def test_the_job_reports_on_the_written_mesh(basilica):
    """The job's report is the survey of the mesh it wrote (the simplified one, small
    enough here to be measured in full)."""
    res = basilica
    t = res.stats["thickness"]
    rep, _ = printprep.thickness_survey(res.vertices, res.faces)
    assert t["method"] == rep["method"]
    for k in (*FIELDS, "median_mm"):
        assert t[k] == rep[k], k
    assert t["min_at_mm"] == pytest.approx(list(res.vertices[rep["min_at"]]))


def test_dkw_epsilon():
    """n draws give |F_n - F| <= sqrt(ln(2 / alpha) / 2 n) with probability 1 - alpha:
    checked on 400 seeded uniform samples of 500 against the bound at alpha = 0.05 (the
    share over it within 3 binomial sigma of alpha)."""
    eps = printprep.dkw_epsilon(500, 0.05)
    assert eps == pytest.approx(np.sqrt(np.log(40.0) / 1000.0))
    rng = np.random.default_rng(3)
    x = np.sort(rng.uniform(size=(400, 500)), axis=1)
    k = np.arange(1, 501) / 500.0
    sup = np.maximum(np.abs(k - x), np.abs(k - 1 / 500.0 - x)).max(axis=1)
    assert (sup > eps).mean() <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 400)    # binomial: 3 sigma over alpha
    assert (sup > 0.5 * eps).mean() > 0.2                                 # and not a vacuous bound


def test_grid_casts_with_directions_of_any_length(ring):
    """The bounding-sphere test takes the segment's nearest point at (e . d) / (d . d): rays of
    length 2 and 0.5 along unit directions hit where the twin says, in units of d (with the
    nearest point taken at e . d, a ray of length 2 passed its triangles' spheres by and
    found nothing within smax)."""
    v, f, n = ring
    org = v[:60] - 1e-5 * n[:60]
    for scale in (2.0, 0.5):
        d = -n[:60] * scale
        kw = dict(smax=4.0 / scale)
        got = D.ChordGrid(v, f).exits(org, d, **kw)
        want = D.ray_exits_np(org, d, v, f, **kw)
        fin = np.isfinite(want)
        assert fin.sum() > 50 and np.array_equal(np.isfinite(got), fin), scale
        assert np.allclose(got[fin], want[fin], rtol=1e-12, atol=1e-12), scale


def test_the_report_sorts_only_the_chords_under_inf_and_says_what_the_full_sort_says():
    """thickness_report sorts only the chords under +inf (a survey's are mostly inf): every
    figure, min_at included, is its full-sort twin's, bit for bit, over random chords with
    ties, infs (most of them, as a survey leaves them), -inf, NaN, zero and negative areas,
    limits and empty input; a chord measured at the 512 classic survey's scale included."""
    rng = np.random.default_rng(5)
    vals = np.array([0.1, 0.2, 0.5, 1.0, 2.0, np.inf, -np.inf, np.nan, 0.3])
    for trial in range(2000):
        n = int(rng.integers(0, 40))
        if trial % 2:
            t = rng.choice(vals, size=n, p=[.1, .1, .1, .1, .1, .3, .02, .03, .15])
        else:
            t = rng.exponential(1.0, n)
        if trial % 5 == 0:
            t[rng.random(n) < 0.9] = np.inf
        w = rng.random(n) * (rng.random(n) < 0.9)
        if n and trial % 37 == 0:
            w[0] = -0.1
        if n and trial % 41 == 0:
            w[0] = np.nan
        limit = (None, 0.3, 0.0)[trial % 3]
        with np.errstate(all="ignore"):
            got = printprep.thickness_report(t, w, limit=limit)
            want = printprep.thickness_report_sorted(t, w, limit=limit)
        assert repr(got) == repr(want), (t, w)
    t = np.full(200_000, np.inf)
    t[rng.choice(t.size, 9000, replace=False)] = rng.exponential(0.5, 9000)
    w = rng.random(t.size)
    assert repr(printprep.thickness_report(t, w, limit=0.8)) == repr(printprep.thickness_report_sorted(t, w, limit=0.8))
    t[:] = 0.25   # every chord finite: the clamp at the last one, as the full sort's
    assert repr(printprep.thickness_report(t, w)) == repr(printprep.thickness_report_sorted(t, w))
