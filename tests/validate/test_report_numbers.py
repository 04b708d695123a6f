"""Every number the validation and budget reports print, against an independent oracle, on
inputs where a plausible bug changes it: percentiles of unsorted data, an exact-half
majority, boundary distances of hand-built masks with known answers (also when the two
kinds of wrong pixel differ in count), depths only over pixels both hit, the c = 0 level
error (DE = 0.5 |p| ln |p| exactly), and the mesh budget's scaling with the print size.

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import math

import numpy as np
import pytest

from qjulia.validate import accuracy as A
from qjulia.validate import budget as B
from qjulia.validate.metrics import compare_view, vertex_level_error


def linear_percentile(x, p):
    """The textbook linear-interpolation percentile (numpy's default method), by hand."""
    s = sorted(float(v) for v in np.ravel(x))
    r = p / 100.0 * (len(s) - 1)
    lo = int(math.floor(r))
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (r - lo) * (s[hi] - s[lo])


# ----------------------------------------------------------------------------
# compare_view: depth percentiles over the pixels both hit

def test_depth_percentiles_are_over_unsorted_pixels_both_hit_in_voxels():
    """Depth errors (k^2, k = 0..19, in a shuffled order over 20 pixels both masks hit) in
    voxels of 0.25: median 90.5, p95 325.85, max 361; pixels only one mask hits (depth inf or
    wild on the other side) play no part. Catches: the percentile taken from the unsorted
    array, the mean for the median, p90 for p95, depths over the union, depths in scene units
    (not divided by the voxel)."""
    rng = np.random.default_rng(7)
    H, W = 6, 9
    m = np.zeros((H, W), bool)
    s = np.zeros((H, W), bool)
    both = [(r, c) for r in range(1, 5) for c in range(1, 6)]          # 20 pixels
    for r, c in both:
        m[r, c] = s[r, c] = True
    m[0, 0] = True                                                      # march only
    s[5, 8] = True                                                      # mesh only
    err_vox = (np.arange(20.0) ** 2)[rng.permutation(20)]
    assert not np.all(np.diff(err_vox) >= 0)                            # really unsorted
    voxel = 0.25
    m_t = np.full((H, W), np.inf)
    s_t = np.full((H, W), np.inf)
    for (r, c), e in zip(both, err_vox):
        m_t[r, c] = 100.0 + 0.01 * c
        s_t[r, c] = m_t[r, c] + (e * voxel if (r + c) % 2 else -e * voxel)   # both signs
    m_t[0, 0] = 50.0
    s_t[5, 8] = -50.0
    v = compare_view("v", m, m_t, s, s_t, voxel)
    assert v.depth_median == pytest.approx(linear_percentile(err_vox, 50), rel=1e-12)
    assert v.depth_median == pytest.approx(90.5, rel=1e-12)
    assert v.depth_p95 == pytest.approx(linear_percentile(err_vox, 95), rel=1e-12)
    assert v.depth_p95 == pytest.approx(324 + 0.05 * (361 - 324), rel=1e-12)
    assert v.depth_max == pytest.approx(361.0, rel=1e-12)
    assert v.march_pixels == 21 and v.mesh_pixels == 21 and v.march_only == 1 and v.mesh_only == 1
    assert v.iou == pytest.approx(20 / 22, rel=1e-12)


def test_no_pixel_hit_by_both_gives_zero_depth_errors():
    m = np.zeros((4, 5), bool)
    s = np.zeros((4, 5), bool)
    m[0, 0] = s[3, 4] = True
    v = compare_view("v", m, np.ones((4, 5)), s, np.ones((4, 5)), 1.0)
    assert (v.depth_median, v.depth_p95, v.depth_max, v.iou) == (0.0, 0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------
# compare_view: boundary distances

def _bands(H=24, W=40):
    """March: rows 4..19, columns 8..19. Mesh: rows 4..19, columns 9..23. March-only pixels
    are column 8 (16, each 1 px from the mesh's edge at column 9); mesh-only pixels are
    columns 20..23 (64, at 1, 2, 3, 4 px from the march's edge at column 19)."""
    m = np.zeros((H, W), bool)
    s = np.zeros((H, W), bool)
    m[4:20, 8:20] = True
    s[4:20, 9:24] = True
    return m, s


def test_boundary_distances_of_two_bands_with_known_answers():
    """Mean over all 80 wrong pixels (16 x 1 + 16 x (1 + 2 + 3 + 4)) / 80 = 2.2, max 4.
    Catches: the mean of the two sides' means (1.75), each wrong pixel measured to its own
    mask's edge instead of the other's (the march-only column is on the march edge: 0), the
    max of one side only, and the counts and IoU by set arithmetic."""
    m, s = _bands()
    t = np.ones(m.shape)
    for a, b in ((m, s), (s, m)):          # symmetric in which is the march
        v = compare_view("v", a, t, b, t, 1.0)
        assert v.boundary_mean_px == pytest.approx(2.2, rel=1e-12)
        assert v.boundary_max_px == pytest.approx(4.0, rel=1e-12)
    v = compare_view("v", m, t, s, t, 1.0)
    assert (v.march_pixels, v.mesh_pixels, v.march_only, v.mesh_only) == (192, 240, 16, 64)
    assert v.iou == pytest.approx(176 / 256, rel=1e-12)


def test_boundary_distance_is_euclidean_to_the_nearest_edge_pixel():
    """One mesh-only pixel diagonally off a march square's corner, (3, 4) px away: 5 px."""
    m = np.zeros((20, 30), bool)
    m[2:8, 3:10] = True                    # corner pixel (7, 9)
    s = m.copy()
    s[10, 13] = True                       # (7 + 3, 9 + 4)
    v = compare_view("v", m, np.ones(m.shape), s, np.ones(m.shape), 1.0)
    assert v.boundary_max_px == pytest.approx(5.0, rel=1e-12) and v.boundary_mean_px == pytest.approx(5.0)


def test_boundary_distance_without_the_other_silhouette_is_the_longer_image_side():
    """The mesh misses the view entirely on a 24 x 40 image: every march pixel is wrong, at
    the fallback distance max(H, W) = 40 (not H = 24)."""
    m, _ = _bands()
    s = np.zeros_like(m)
    v = compare_view("v", m, np.ones(m.shape), s, np.ones(m.shape), 1.0)
    assert v.boundary_max_px == 40.0 and v.boundary_mean_px == 40.0
    assert v.iou == 0.0 and v.march_only == m.sum() and v.mesh_only == 0
    v = compare_view("v", s, np.ones(m.shape), m, np.ones(m.shape), 1.0)     # the other way round
    assert v.boundary_max_px == 40.0 and v.mesh_only == m.sum()


# ----------------------------------------------------------------------------
# supersampled pixels: majority and mean depth

def _samples(counts, n, rng):
    """(H*n, W*n) sample hits / depths from per-pixel hit counts (H, W): the hits of each
    pixel's n x n samples at random places, depths distinct."""
    H, W = counts.shape
    hit = np.zeros((H * n, W * n), bool)
    t = rng.uniform(1.0, 9.0, hit.shape)
    for r in range(H):
        for c in range(W):
            cells = rng.permutation(n * n)[:counts[r, c]]
            for k in cells:
                hit[r * n + k // n, c * n + k % n] = True
    return hit, t


@pytest.mark.parametrize("n", [2, 3])
def test_per_pixel_hits_exact_half_and_mean_over_hit_samples(n):
    """A pixel hits when at least half its samples do: with ssaa 2, 2 of 4 hits (exact half);
    with ssaa 3, 5 of 9 hits and 4 of 9 misses. Its depth is the mean over the samples that
    hit. Non-square (2 x 3 pixels). Catches: a strict majority (> half), half computed with
    integer division (4 >= 9 // 2), the mean over all n^2 samples, the reshape with rows and
    columns swapped."""
    rng = np.random.default_rng(n)
    counts = (np.array([[4, 3, 2], [1, 0, 2]]) if n == 2 else np.array([[5, 4, 9], [0, 8, 3]]))
    hit, t = _samples(counts, n, rng)
    ph, pt = A.per_pixel_hits(hit, t, n)
    assert ph.shape == (2, 3)
    for r in range(2):
        for c in range(3):
            blk_h = hit[r * n:(r + 1) * n, c * n:(c + 1) * n]
            blk_t = t[r * n:(r + 1) * n, c * n:(c + 1) * n]
            want = 2 * blk_h.sum() >= n * n
            assert ph[r, c] == want, (r, c, blk_h.sum())
            if want:
                assert pt[r, c] == pytest.approx(blk_t[blk_h].mean(), rel=1e-12)
            else:
                assert pt[r, c] == math.inf
    if n == 2:
        assert ph.tolist() == [[True, True, True], [False, False, True]]
    else:
        assert ph.tolist() == [[True, False, True], [False, True, False]]


def test_render_errors_depth_p95_over_unsorted_pixels_both_hit():
    """Depth errors in pixel footprints (|t - t_ref| / (t_ref * pixel_angle)) of 0..19
    footprints, shuffled, at varying reference depths: p95 = 18.05, mean 9.5; a pixel only
    one side hits does not count. Catches: the p95 of the unsorted array, the footprint at a
    fixed depth, the error over the union."""
    rng = np.random.default_rng(3)
    H, W = 4, 6
    ref_t = rng.uniform(2.0, 5.0, (H, W))
    pa = 0.01
    e = rng.permutation(np.arange(20.0)).reshape(4, 5)
    hit = np.zeros((H, W), bool)
    hit[:, :5] = True
    ref_hit = hit.copy()
    ref_hit[0, 5] = True                                  # only the reference hits
    t = np.full((H, W), np.inf)
    t[:, :5] = ref_t[:, :5] + e * ref_t[:, :5] * pa * np.where(rng.random((4, 5)) < 0.5, 1, -1)
    ref = A.RenderReference(np.zeros((H, W, 3), np.uint8), ref_hit, np.where(ref_hit, ref_t, np.inf), pa, {}, 0, 0)
    r = A.render_errors(np.zeros((H, W, 3), np.uint8), hit, t, ref)
    assert r["depth_p95_px"] == pytest.approx(linear_percentile(e, 95), rel=1e-9)
    assert r["depth_p95_px"] == pytest.approx(18.05, rel=1e-9)
    assert r["depth_mean_px"] == pytest.approx(9.5, rel=1e-9)
    assert r["iou"] == pytest.approx(20 / 21, rel=1e-12)


# ----------------------------------------------------------------------------
# vertex level error on the exact c = 0 oracle

def test_vertex_level_error_on_the_c0_ball_is_the_closed_form():
    """Vertices at shuffled radii 1.02..1.6 in random directions: |0.5 r ln r - level| / voxel,
    median and p95 by hand. Catches: percentiles of the unsorted errors, the error not in
    voxels, a signed error (its median)."""
    from qjulia.scene import Julia
    rng = np.random.default_rng(11)
    r = rng.permutation(np.linspace(1.02, 1.6, 23))
    d = rng.normal(size=(23, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * r[:, None]
    level, voxel = 0.12, 0.03
    want = np.abs(0.5 * r * np.log(r) - level) / voxel
    got = vertex_level_error(pts, Julia(c=(0, 0, 0, 0), iterations=30, bailout=1e3), 30, level, voxel)
    assert got["vertices"] == 23
    assert got["median"] == pytest.approx(linear_percentile(want, 50), rel=1e-9)
    assert got["p95"] == pytest.approx(linear_percentile(want, 95), rel=1e-9)
    assert got["max"] == pytest.approx(want.max(), rel=1e-9)


# ----------------------------------------------------------------------------
# mesh distances: the one-sided 99th percentile

def test_mesh_distances_p99_of_unsorted_offsets():
    """Five small triangles parallel to a far sheet (x = 10) at shuffled x: every sample of a
    triangle (3 vertices and its centroid) is 10 - x from the sheet; the one-sided p99, mean
    and max by hand, times the mm scale. Catches: the p99 of the unsorted distances, the
    scale left out of one statistic."""
    xs = np.array([5.0, 1.0, 9.0, 3.0, 7.0])
    va = np.concatenate([[[x, 2.0 * i, 0.0], [x, 2.0 * i + 1, 0.0], [x, 2.0 * i, 1.0]] for i, x in enumerate(xs)])
    fa = np.arange(15).reshape(5, 3)
    sheet = np.array([[10, -50, -50], [10, 50, -50], [10, 50, 50], [10, -50, 50]], float)
    fs = np.array([[0, 1, 2], [0, 2, 3]])
    d = A.mesh_distances(va, fa, sheet, fs, mm_per_unit=2.0)
    dist = 2.0 * np.concatenate([np.repeat(10 - xs, 3), 10 - xs])   # vertices, then centroids
    assert d["p99_ab_mm"] == pytest.approx(linear_percentile(dist, 99), rel=1e-9)
    assert d["mean_ab_mm"] == pytest.approx(dist.mean(), rel=1e-9)
    assert d["hausdorff_ab_mm"] == pytest.approx(18.0, rel=1e-9)
    assert d["p99_mm"] >= d["p99_ab_mm"] and d["hausdorff_mm"] >= 18.0


# ----------------------------------------------------------------------------
# the mesh budget scales with the print size

POWER_MODEL = {"mesh": {"resolutions": [64, 128, 256], "hausdorff_mm_at_80": [0.8, 0.4, 0.2],
                        "simplify_share": 0.25, "trained_on": []}}


def power_predict(n, size_mm):
    """The model above is error = 0.8 mm * 64 / n at 80 mm (slope -1 in log-log, so the
    interpolation and the extrapolation on either side are this line); errors scale with
    the print size."""
    return 0.8 * 64 / n * size_mm / 80.0


def _scene(size_mm, tolerance_mm=0.05):
    import dataclasses

    from qjulia import Scene
    s = Scene()
    return dataclasses.replace(s, print=dataclasses.replace(s.print, size_mm=size_mm, tolerance_mm=tolerance_mm))


@pytest.mark.parametrize("size_mm, tol", [(20.0, 1.0), (80.0, 1.0), (200.0, 1.0), (200.0, 0.3), (35.0, 0.07)])
def test_mesh_budget_resolution_scales_with_the_print_size(size_mm, tol):
    """The coarsest multiple of 16 whose predicted error at this print size leaves a quarter
    of the budget to the simplifier, found by hand from the closed form. Catches: the print
    size ignored (80 mm assumed), its ratio inverted, the share given to the grid instead of
    the simplifier, the simplifier's share not what is left."""
    want = next((n for n in range(16, 4097, 16) if power_predict(n, size_mm) <= 0.75 * tol), None)
    assert want is not None
    sc, info = B.choose_mesh(_scene(size_mm), tol, model=POWER_MODEL)
    assert info["met_prediction"] and info["resolution"] == want == sc.mesh.resolution, (info, want)
    assert info["predicted_raw_mm"] == pytest.approx(power_predict(want, size_mm), rel=1e-9)
    assert info["simplify_tolerance_mm"] == pytest.approx(tol - power_predict(want, size_mm), rel=1e-9)
    # by construction: the raw error and the simplifier's bound add up to the tolerance, not past it
    assert info["predicted_raw_mm"] + info["simplify_tolerance_mm"] == pytest.approx(tol, rel=1e-12)


def test_mesh_budget_by_hand_at_three_sizes():
    """Written out: at 1 mm, 20 mm needs 32 (12.8 / n <= 0.75), 80 mm needs 80
    (51.2 / n <= 0.75), 200 mm needs 176 (128 / n <= 0.75); twice the size and twice the
    tolerance is the same grid."""
    got = [B.choose_mesh(_scene(s), 1.0, model=POWER_MODEL)[1]["resolution"] for s in (20.0, 80.0, 200.0)]
    assert got == [32, 80, 176]
    for s, t in ((40.0, 0.5), (100.0, 0.3)):
        a = B.choose_mesh(_scene(s), t, model=POWER_MODEL)[1]["resolution"]
        b = B.choose_mesh(_scene(2 * s), 2 * t, model=POWER_MODEL)[1]["resolution"]
        assert a == b


def test_mesh_budget_is_not_optimistic_below_the_coarsest_measured_resolution():
    """Coarser than the model's first resolution the error is extrapolated with the first
    slope, as past the finest with the last: a grid of 16 is not predicted to be as good as
    one of 48. The shipped model (first resolutions 48 and 64) at 20 mm and 4 mm: 48 predicts
    3.03 mm (room 3.2), 32 and 16 more (4.5, 8.8 mm), so 48; a flat extrapolation chose 16
    with a prediction of 3.03 mm. Catches: the table held flat below its first entry."""
    m = B.load_model()["mesh"]
    r, h = np.asarray(m["resolutions"], float), np.asarray(m["hausdorff_mm_at_80"], float) * 20.0 / 80.0
    s0 = min(math.log(h[1] / h[0]) / math.log(r[1] / r[0]), -0.25)

    def first_slope(n):
        return h[0] * (n / r[0]) ** s0

    def predicted(n):   # (within the table: log-log interpolation)
        return first_slope(n) if n < r[0] else math.exp(np.interp(math.log(n), np.log(r), np.log(h)))
    room = (1 - m["simplify_share"]) * 4.0
    want = next(n for n in range(16, int(r[-1]) + 1, 16) if predicted(n) <= room)
    _, info = B.choose_mesh(_scene(20.0), 4.0)
    assert info["resolution"] == want == 48, (info, want)
    for n in (16, 32):
        _, i = B.choose_mesh(_scene(20.0), first_slope(n) / (1 - m["simplify_share"]) * 1.0001)
        assert i["resolution"] == n and i["predicted_raw_mm"] == pytest.approx(first_slope(n), rel=1e-9)
    # and with the power-law model, below its first resolution (64) the line goes on
    _, i = B.choose_mesh(_scene(80.0), 0.8 * 64 / 32 / 0.75 * 1.0001, model=POWER_MODEL)
    assert i["resolution"] == 32 and i["predicted_raw_mm"] == pytest.approx(1.6, rel=1e-9)


def test_mesh_budget_out_of_reach_falls_back_to_the_finest():
    """200 mm at 0.01 mm: even 4096 predicts 0.03125 mm > 0.0075: not met, 4096, and no
    simplification (the budget left is negative; the scene's own tolerance would add to it)."""
    _, info = B.choose_mesh(_scene(200.0, tolerance_mm=0.05), 0.01, model=POWER_MODEL)
    assert not info["met_prediction"] and info["resolution"] == 4096
    assert info["predicted_raw_mm"] == pytest.approx(power_predict(4096, 200.0), rel=1e-9)
    assert info["simplify_tolerance_mm"] == 0.0


def test_shipped_mesh_budget_grows_with_the_print_size():
    """With the shipped model: for one tolerance a bigger print needs at least as fine a grid,
    and a print k times bigger with a k times looser tolerance gets the same grid."""
    res = [B.choose_mesh(_scene(s), 0.2)[1]["resolution"] for s in (20.0, 80.0, 200.0)]
    assert res[0] <= res[1] <= res[2] and res[0] < res[2], res
    assert B.choose_mesh(_scene(20.0), 0.05)[1]["resolution"] == B.choose_mesh(_scene(80.0), 0.2)[1]["resolution"]
