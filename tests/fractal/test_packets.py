"""The packet kernels against the scalar reference kernels they replace: same hit mask,
identical step and iteration counts, depth within 1e-12 relative (the benchmark scene
included), the same shadows, point values and normals to rounding, the same mesh
samples; the polynomial log against libm; the task layout covers every job once."""
import logging

import numpy as np
import pytest
from numba import njit

from qjulia.fractal import kernels as S
from qjulia.fractal import packets as KP
from qjulia.fractal.params import FAULT_INF, FAULT_NAN, pack_julia, trace_params
from qjulia.march.camera import PinholeCamera
from qjulia.march.tracer import shadow_visibility, surface_normals, trace, trace_dirs
from qjulia.scene import Julia, RenderSettings

BENCH = Julia(c=(-0.2, 0.8, 0.0, 0.0), iterations=128, bailout=4.0)   # tools/bench_render.py's scene
FOUR_D = Julia(c=(-0.2, 0.4, -0.4, -0.4), iterations=20, bailout=1e3)   # c3 != 0: the orbit leaves the 3D slice
ROTATED = Julia(c=(-1, 0.2, 0, 0), slice=0.2, basis=[[0.8, 0, 0, 0.6], [0, 1, 0, 0], [0, 0, 1, 0]])
DUST = Julia(c=(0.18, 0.88, 0.24, 0.16), iterations=8, bailout=4.0)


def rays(w, h, pos=(0.0, -3.2, 0.6), fov=40.0):
    cam = PinholeCamera.look_at(pos, (0, 0, 0), (0, 0, 1), fov, w, h)
    return np.asarray(cam.position, float), cam.rays().reshape(-1, 3)


def assert_same_trace(a, b):
    ta, sa, na, ia = a
    tb, sb, nb, ib = b
    assert np.array_equal(sa, sb), f"{int((sa != sb).sum())} rays changed status"
    assert np.array_equal(na, nb) and np.array_equal(ia, ib)
    hit = sa != 0
    assert np.array_equal(np.isinf(ta), np.isinf(tb))
    assert np.all(np.abs(ta[hit] - tb[hit]) <= 1e-12 * np.abs(tb[hit])), np.max(np.abs(ta[hit] - tb[hit]))


def test_packet_tracer_matches_scalar_on_the_benchmark_scene():
    """The benchmark's settings (128 iterations, bailout 4, eps 0.001) at 192^2."""
    eye, d = rays(192, 192)
    T = trace_params(BENCH, 0.001, 0.0, 1.0, 0.0, 512)
    P = pack_julia(BENCH)
    a = trace_dirs(eye, d, P, T, backend="numba")
    b = trace_dirs(eye, d, P, T, backend="scalar")
    assert_same_trace(a, b)
    assert (a[1] != 0).mean() > 0.2 and a[2].max() > 50      # the scene has hits and long rays


@pytest.mark.parametrize("julia,eps,cap,max_steps,refine", [
    (FOUR_D, 0.0, 0.0, 300, 0),            # pixel eps, 4-D c
    (ROTATED, 0.002, 0.05, 300, 0),         # rotated slice, step cap
    (DUST, 0.001, 0.0, 300, 0),
    (Julia(c=(-0.2, 0.8, 0, 0), iterations=12), 0.003, 0.0, 7, 0),   # many exhausted rays
    (Julia(c=(-0.2, 0.8, 0, 0), iterations=12), 0.003, 0.0, 300, 4),  # bisection refinement
    (FOUR_D, 0.003, 0.0, 300, 3),
], ids=["4d-pixel-eps", "rotated-cap", "dust", "exhausted", "refine", "4d-refine"])
def test_packet_tracer_matches_scalar(julia, eps, cap, max_steps, refine):
    eye, d = rays(70, 50)
    e1 = 0.0 if eps else 1.5 * 0.7 / 50
    step = 0.4 if julia is DUST else 1.0
    T = trace_params(julia, eps, e1, step, cap, max_steps, eye_distance=float(np.linalg.norm(eye)),
                     refine=refine)
    P = pack_julia(julia)
    assert_same_trace(trace_dirs(eye, d, P, T, backend="numba"), trace_dirs(eye, d, P, T, backend="scalar"))


@pytest.mark.parametrize("m", [0, 1, 5, 31, 33, 200])
def test_packet_tracer_few_rays(m):
    """Fewer rays than lanes, a partial last segment, a single task."""
    eye, d = rays(20, 10)
    d = np.ascontiguousarray(d[:m])
    T = trace_params(BENCH, 0.001, 0.0, 1.0, 0.0, 512)
    P = pack_julia(BENCH)
    assert_same_trace(trace_dirs(eye, d, P, T, backend="numba"), trace_dirs(eye, d, P, T, backend="scalar"))


def test_packet_trace_render_matches_scalar_backend():
    """The whole trace (hits, escape counts, traps, normals) on the packet and scalar paths."""
    cam = PinholeCamera.look_at((0, -3.2, 0.4), (0, 0, 0), (0, 0, 1), 40.0, 48, 40)
    for j in (Julia(c=(-0.2, 0.8, 0, 0), iterations=10), FOUR_D):
        a, _ = trace(cam, j, RenderSettings(max_steps=200), backend="numba")
        b, _ = trace(cam, j, RenderSettings(max_steps=200), backend="scalar")
        for k in ("hit", "status", "steps", "iterations", "escape"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), k
        assert np.allclose(a.trap, b.trap, rtol=1e-12, atol=0)
        assert np.allclose(a.normal, b.normal, rtol=0, atol=1e-9)


def surface_points(julia, w=64, h=48):
    cam = PinholeCamera.look_at((0, -3.2, 0.4), (0, 0, 0), (0, 0, 1), 40.0, w, h)
    hits, P = trace(cam, julia, RenderSettings(epsilon=1e-3, max_steps=300), backend="scalar")
    return hits.position[hits.hit], hits.normal[hits.hit], P


@pytest.mark.parametrize("julia", [Julia(c=(-0.2, 0.8, 0, 0), iterations=12), FOUR_D, ROTATED],
                         ids=["classic", "4d", "rotated"])
@pytest.mark.parametrize("soft", [True, False], ids=["soft", "hard"])
def test_packet_shadows_match_scalar(julia, soft):
    pts, nrm, P = surface_points(julia)
    start = pts + nrm * 4e-3
    R = julia.slice_radius
    for light in ([-0.5, -1.0, 0.8], [0.8, 0.3, 0.2]):
        a, ka = shadow_visibility(start, light, P, R, eps=1e-3, soft=soft, step_scale=0.9, backend="numba",
                                  with_steps=True)
        b, kb = shadow_visibility(start, light, P, R, eps=1e-3, soft=soft, step_scale=0.9, backend="scalar",
                                  with_steps=True)
        assert np.array_equal(ka, kb) and ka.min() >= 1          # the same DE evaluations, ray by ray
        assert np.array_equal(a == 0, b == 0) and np.array_equal(a == 1, b == 1)
        assert np.allclose(a, b, rtol=1e-9, atol=0)
        assert 0 < (a == 0).mean() < 1                              # some points in shadow, some lit
    few = shadow_visibility(start[:3], [0, 0, 1], P, R, eps=1e-3, soft=soft, max_steps=2, backend="numba")
    assert np.array_equal(few, shadow_visibility(start[:3], [0, 0, 1], P, R, eps=1e-3, soft=soft,
                                                 max_steps=2, backend="scalar"))


@pytest.mark.parametrize("soft", [True, False], ids=["soft", "hard"])
def test_hit_shadows_in_one_call_match_the_twin(soft):
    """The renderer's shadow rays (every light in one kernel call, the start points and the
    n . l test computed in the kernel from the hits in place) against the twin (numpy's
    p + n offset, the n . l test, then one shadow_visibility call per light): the same
    visibilities with the packet kernel (bit for bit) and the scalar one's (to rounding);
    the unlit faces get 1 and no ray, and shadow and light both occur."""
    from qjulia.march.tracer import hit_shadow_visibility
    julia = Julia(c=(-0.2, 0.8, 0, 0), iterations=12)
    cam = PinholeCamera.look_at((0, -3.2, 0.4), (0, 0, 0), (0, 0, 1), 40.0, 64, 48)
    hits, P = trace(cam, julia, RenderSettings(epsilon=1e-3, max_steps=300), backend="scalar")
    at = np.flatnonzero(hits.hit)[::2]                     # a subset of the rows, as the renderer's hits are
    pts, nrm = hits.position.reshape(-1, 3), hits.normal.reshape(-1, 3)
    lights = ([-0.5, -1.0, 0.8], [0.8, 0.3, 0.2], [0.0, 0.0, -2.0])
    kw = dict(offset=4e-3, eps=1e-3, soft=soft, step_scale=0.9)
    a, ka = hit_shadow_visibility(pts, nrm, at, lights, P, julia.slice_radius, with_steps=True, **kw)
    start = np.take(pts, at, axis=0) + np.take(nrm, at, axis=0) * 4e-3
    steps = 0                                              # the DE evaluations of the lit rows' rays
    for k, d in enumerate(lights):
        n, l = np.take(nrm, at, axis=0), np.asarray(d) / np.linalg.norm(d)
        lit = (n[:, 0] * l[0] + n[:, 1] * l[1]) + n[:, 2] * l[2] > 0
        assert 0 < lit.mean() < 1
        assert np.all(a[k, ~lit] == 1.0)
        v, st = shadow_visibility(start[lit], d, P, julia.slice_radius, eps=1e-3, soft=soft, step_scale=0.9,
                                  backend="numba", with_steps=True)
        assert np.array_equal(a[k, lit], v)
        steps += int(st.sum())
        assert 0 < (a[k, lit] == 0).mean() < 1
    assert ka == steps > 0                                 # and no evaluation counted for an unlit face
    b, kb = hit_shadow_visibility(pts, nrm, at, lights, P, julia.slice_radius, backend="scalar", with_steps=True, **kw)
    assert a.shape == b.shape == (len(lights), at.size) and kb == ka
    assert np.array_equal(a == 0, b == 0) and np.array_equal(a == 1, b == 1)
    assert np.allclose(a, b, rtol=1e-9, atol=0)


@pytest.mark.parametrize("julia", [Julia(c=(-0.2, 0.8, 0, 0), iterations=12), FOUR_D, ROTATED, DUST,
                                   Julia(c=(-0.2, 0.8, 0, 0), iterations=1000, bailout=1e6)],
                         ids=["classic", "4d", "rotated", "dust", "deep"])
def test_packet_point_values_match_scalar(julia):
    rng = np.random.default_rng(5)
    pts = rng.uniform(-1.6, 1.6, (5000, 3))
    pts[:3] = 0.0                                                   # the critical point
    P = pack_julia(julia)
    m = pts.shape[0]
    a = (np.empty(m), np.empty(m, np.int64), np.empty(m))
    b = (np.empty(m), np.empty(m, np.int64), np.empty(m))
    KP.de_points(pts, P, *a)
    S.de_points(pts, P, *b)
    assert np.array_equal(a[1], b[1])
    assert np.array_equal(a[0] > 0, b[0] > 0)
    pos = b[0] > 0
    # FMA contraction moves the orbit by ulps, which 1000 iterations amplify to ~1e-11
    assert np.all(np.abs(a[0][pos] - b[0][pos]) <= 1e-9 * b[0][pos])
    assert np.allclose(a[2], b[2], rtol=1e-9, atol=0)


@pytest.mark.parametrize("julia", [Julia(c=(-0.2, 0.8, 0, 0), iterations=12), FOUR_D, ROTATED],
                         ids=["classic", "4d", "rotated"])
@pytest.mark.parametrize("method", ["analytic", "central"])
def test_packet_normals_match_scalar(julia, method):
    pts, _, P = surface_points(julia)
    pts = np.concatenate([pts, np.zeros((1, 3))])                  # q = 0 start: no gradient
    a = surface_normals(pts, P, method=method, h=2e-4, backend="numba")
    b = surface_normals(pts, P, method=method, h=2e-4, backend="scalar")
    assert np.allclose(a, b, rtol=0, atol=1e-9), np.abs(a - b).max()
    assert np.array_equal(np.all(a == 0, axis=1), np.all(b == 0, axis=1))


@pytest.mark.parametrize("julia", [BENCH, FOUR_D, ROTATED, DUST], ids=["bench", "4d", "rotated", "dust"])
def test_hit_surface_is_normals_and_point_values_in_one_pass(julia):
    """The render's one pass at the hits (hit_surface) gives the normals of normals_analytic bit
    for bit (the eye-facing fallback where there is no gradient), the escape counts of
    de_points exactly and their traps to rounding; misses get NaN, 0, 0, 0. And the tracer's
    numpy twin of the whole step (hit points, point values, normals) agrees."""
    from qjulia.march.tracer import _surface
    eye, d = rays(60, 44)
    T = trace_params(julia, 0.001, 0.0, 1.0, 0.0, 300)
    P = pack_julia(julia)
    t, st, _, _ = trace_dirs(eye, d, P, T, backend="numba")
    hit = st != 0
    pts = eye + t[:, None] * d
    pts[np.flatnonzero(hit)[:2]] = 0.0          # q = 0 (slice through 0): no gradient, the normal faces the eye
    m = t.size
    nrm, esc, trap = np.empty((m, 3)), np.empty(m, np.int32), np.empty(m)
    pos = pts.copy()
    KP.hit_surface(pos, d, st, P, nrm, esc, trap)
    assert 0.05 < hit.mean() < 0.8
    assert np.all(np.isnan(pos[~hit])) and np.array_equal(pos[hit], pts[hit])
    assert not nrm[~hit].any() and not esc[~hit].any() and not trap[~hit].any()
    want = np.empty((int(hit.sum()), 3))
    KP.normals_analytic(pts[hit], P, want)
    bad = ~np.any(want != 0, axis=1)
    assert bad.sum() >= (0 if julia is ROTATED else 2)       # the rotated slice does not pass through q = 0
    want[bad] = -d[hit][bad]
    assert np.array_equal(nrm[hit], want)
    de, n, tr = np.empty(len(want)), np.empty(len(want), np.int64), np.empty(len(want))
    KP.de_points(pts[hit], P, de, n, tr)
    assert np.array_equal(esc[hit], n)
    assert np.allclose(trap[hit], tr, rtol=1e-12, atol=0)
    tw = _surface(eye, d, t, hit, P, RenderSettings(), 0.001, 0.0, None, "numpy")
    assert np.array_equal(np.isnan(tw[0]), ~hit[:, None].repeat(3, 1))
    good = hit & np.all(tw[0] == pts, axis=1)   # the twin's own points (not the two zeroed above)
    assert good.sum() == hit.sum() - 2
    assert np.array_equal(tw[2][good], esc[good])
    assert np.allclose(tw[1][good], nrm[good], rtol=0, atol=1e-9)
    assert np.allclose(tw[3][good], trap[good], rtol=1e-12, atol=0)
    # the render's call: the kernel makes the hit points eye + t d itself, numpy's to the last bit
    with np.errstate(invalid="ignore"):
        want_pos = eye + t[:, None] * d
    pos2, nrm2, esc2, trap2 = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, np.int32), np.empty(m)
    KP.hit_surface(pos2, d, st, P, nrm2, esc2, trap2, eye=eye, t=t)
    assert np.all(np.isnan(pos2[~hit])) and np.array_equal(pos2[hit], want_pos[hit])
    for got, ref_ in ((nrm2, nrm), (esc2, esc), (trap2, trap)):   # as from those points (the two zeroed aside)
        assert np.array_equal(got[good], ref_[good])


@pytest.mark.parametrize("julia", [BENCH, FOUR_D, ROTATED, DUST], ids=["bench", "4d", "rotated", "dust"])
def test_surface_values_are_point_values(julia):
    """The hit-surface kernel's DE values alone (surface_values: the render's ao "de" samples)
    equal de_points: the escape counts exactly, the DE (0 where de_points gives 0) and traps to
    rounding; and the fault seam reaches them."""
    rng = np.random.default_rng(9)
    pts = rng.uniform(-1.6, 1.6, (3000, 3))
    pts[:2] = 0.0
    P = pack_julia(julia)
    m = pts.shape[0]
    de, n, tr = np.empty(m), np.empty(m, np.int64), np.empty(m)
    KP.de_points(pts, P, de, n, tr)
    de2, n2, tr2 = np.empty(m), np.empty(m, np.int32), np.empty(m)
    KP.surface_values(pts, P, de2, n2, tr2)
    assert np.array_equal(n2, n) and 0 < (de > 0).mean() < 1
    assert np.array_equal(de2 > 0, de > 0)
    assert np.allclose(de2, de, rtol=1e-9, atol=0) and np.allclose(tr2, tr, rtol=1e-9, atol=0)
    Pf = pack_julia(julia, fault=(FAULT_NAN, -0.5, 0.5))
    KP.surface_values(pts, Pf, de2, n2, tr2)
    inside = (pts[:, 0] >= -0.5) & (pts[:, 0] <= 0.5)
    assert np.all(np.isnan(de2[inside])) and np.allclose(de2[~inside], de[~inside], rtol=1e-9, atol=0)


@pytest.mark.parametrize("mode", [FAULT_NAN, FAULT_INF], ids=["nan", "inf"])
def test_packet_point_values_keep_the_fault(mode):
    """The fault seam reaches point batches: NaN / +inf DE inside the slab, untouched outside."""
    j = Julia(c=(-2.0, 0, 0, 0), iterations=60, bailout=1e4)
    pts = np.array([[0.0, 1.0, 0.0], [1.5, 1.0, 0.0]])
    P = pack_julia(j, fault=(mode, -0.5, 0.5))
    de, n, trap = (np.empty(2), np.empty(2, np.int64), np.empty(2))
    KP.de_points(pts, P, de, n, trap)
    assert (np.isnan(de[0]) if mode == FAULT_NAN else de[0] == np.inf) and 0 < de[1] < np.inf


@njit(cache=True)
def _plog_all(x, out):
    for i in range(x.shape[0]):
        out[i] = KP.plog(x[i])


def test_polynomial_log_within_one_ulp_of_libm():
    rng = np.random.default_rng(7)
    x = np.concatenate([np.exp(rng.uniform(-700, 700, 200000)), 1.0 + rng.uniform(-1e-6, 1e-6, 20000),
                        rng.uniform(0.5, 2.0, 20000), [1.0, 2.0, 0.5, np.sqrt(2.0), 1e-310, 5e-324,
                                                       np.finfo(float).max, np.finfo(float).tiny]])
    out = np.empty_like(x)
    _plog_all(x, out)
    ref = np.log(x)
    ulp = np.spacing(np.abs(ref))
    err = np.abs(out - ref) / ulp
    assert out[x == 1.0][0] == 0.0
    assert err.max() <= 1.0, (err.max(), x[np.argmax(err)])


@njit
def _convert_all(k, v, out_f, out_i):
    for i in range(k.size):
        out_f[i] = KP._small_i2f(k[i])
        out_i[i] = KP._small_f2i(v[i])


def test_vectorising_int_float_conversions_are_exact():
    """_small_i2f / _small_f2i (the bit trick that replaces float(k) and np.int64(v) in plog
    and the shading's exp and cos) equal the plain conversions over |k| < 2^51, signs, powers
    of two and the ends of the range included."""
    rng = np.random.default_rng(3)
    lim = 2 ** 51 - 1
    k = np.concatenate([np.arange(-1200, 1201), rng.integers(-lim, lim, 100000, endpoint=True),
                        [lim, -lim, 2 ** 50, -(2 ** 50), 2 ** 32, -(2 ** 32) - 1]]).astype(np.int64)
    v = k.astype(np.float64)
    out_f, out_i = np.empty_like(v), np.empty_like(k)
    _convert_all(k, v, out_f, out_i)
    assert np.array_equal(out_f, v)
    assert np.array_equal(out_i, k)


@pytest.mark.parametrize("m,seg,nt", [(1, 64, 1), (64, 64, 1), (65, 64, 2), (1000, 64, 8), (999, 7, 5),
                                      (10, 64, 8), (4096, 64, 8), (12, 4, 3)])
def test_task_layout_covers_every_job_once(m, seg, nt):
    seen = []
    for tk in range(nt):
        size = KP._task_size(tk, m, seg, nt)
        seen.extend(KP._job(tk, p, seg, nt) for p in range(size))
    assert sorted(seen) == list(range(m))


def test_ensure_compiled_announces_a_compile_not_a_slow_load(monkeypatch, caplog):
    """A load in which numba really compiles (its compile events) is announced when the first
    compilation starts and counted and timed when done; a load that is only slow (a busy
    machine, a cold disk) is silent: the announcement is never a guess from the time."""
    import time

    import numba
    calls = []

    @numba.njit(cache=False)
    def fresh(x):
        return x + 1.0

    def compiling(kind):
        calls.append(kind)
        fresh(1.0) if kind == "trace" else None     # the first call compiles it
    monkeypatch.setattr(KP, "_prime", compiling)
    monkeypatch.setattr(KP, "_READY", set())
    with caplog.at_level(logging.INFO, logger="qjulia.compile"):
        KP.ensure_compiled(("trace", "shadow"))
        assert KP.ensure_compiled(("trace",)) == 0.0        # loaded: nothing to do
    msgs = [r.getMessage() for r in caplog.records if r.name == "qjulia.compile"]
    assert calls == ["trace", "shadow"]
    assert len(msgs) == 2 and msgs[0].startswith("compiling the numba kernels") and \
        msgs[1].startswith("compiled 1 numba kernel in "), msgs
    monkeypatch.setattr(KP, "_prime", lambda kind: time.sleep(0.8))     # slow, nothing compiled
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="qjulia.compile"):
        assert KP.ensure_compiled(("points",)) >= 0.8
    assert not [r for r in caplog.records if r.name == "qjulia.compile"]


def test_bad_kernel_name():
    with pytest.raises(ValueError, match="unknown packet kernel"):
        KP.ensure_compiled(("nonsense",))
    assert "nonsense" not in KP._READY


@pytest.mark.parametrize("julia,n", [(Julia(c=(-0.2, 0.8, 0, 0), iterations=10, bailout=16.0), 96),
                                     (FOUR_D, 64), (DUST, 64)], ids=["classic", "4d", "dust"])
def test_packet_sampler_gives_the_same_mesh(julia, n):
    """Seed lines and sub-block flood on the packet kernels: the scalar kernels' samples bit
    for bit, so the same blocks and the same marching-cubes mesh."""
    from qjulia.meshing.extract import mesh_blocks
    from qjulia.meshing.sampling import Grid, sample_sparse
    g = Grid.cube(julia.slice_radius, n)
    P = pack_julia(julia)
    kw = dict(step_scale=0.25 if julia is DUST else 0.5)
    a = sample_sparse(g, P, 0.5 * g.h, backend="numba", **kw)
    b = sample_sparse(g, P, 0.5 * g.h, backend="scalar", **kw)
    assert a.origins.shape[0] > 10
    assert np.array_equal(a.origins, b.origins) and np.array_equal(a.active, b.active)
    assert np.array_equal(a.values, b.values)
    for k in ("line_evals", "seed_blocks", "evaluated_subblocks", "active_subblocks", "active_blocks"):
        assert a.stats[k] == b.stats[k], k
    # both floods may evaluate a shared sample twice when two threads reach it at once
    assert abs(a.stats["de_evals"] - b.stats["de_evals"]) <= 0.01 * b.stats["de_evals"]
    va, fa = mesh_blocks(a.origins, a.values, n, active=a.active)
    vb, fb = mesh_blocks(b.origins, b.values, n, active=b.active)
    assert fa.shape[0] > 100 and np.array_equal(fa, fb) and np.array_equal(va, vb)


def test_packet_line_march_matches_scalar_on_every_line():
    """Edges, counts and evaluations of each seed line, with a small edge buffer (overflow)."""
    from qjulia.fractal import grid_kernels as G
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=10, bailout=16.0)
    P = pack_julia(j)
    n = 80
    h = 3.0 / n
    lo = np.full(3, -1.5)
    u, v = np.meshgrid(np.arange(2, n - 1, 3), np.arange(2, n - 1, 3), indexing="ij")
    for axis in range(3):
        starts = np.zeros((u.size, 3), np.int64)
        others = [a for a in range(3) if a != axis]
        starts[:, others[0]] = u.ravel()
        starts[:, others[1]] = v.ravel()
        outs = []
        for march in (KP.march_lines, G.march_lines):
            e, c, ev = np.zeros((starts.shape[0], 3), np.int64), np.zeros(starts.shape[0], np.int64), \
                np.zeros(starts.shape[0], np.int64)
            march(starts, axis, lo, h, n, 0.5 * h, 1e-3 * h, 0.5, 2.0, P, e, c, ev)
            outs.append((e, c, ev))
        for x, y in zip(*outs):
            assert np.array_equal(x, y)
        assert outs[0][1].max() > 3                                  # some lines overflow the buffer


@pytest.mark.parametrize("mode", [FAULT_NAN, FAULT_INF], ids=["nan", "inf"])
def test_packet_grid_field_treats_a_non_finite_de_as_inside(mode):
    """Sub-block samples in the faulted slab are inside (f = -level), the others as without
    the fault, and the scalar kernel agrees."""
    from qjulia.fractal import grid_kernels as G
    j = Julia(c=(-2.0, 0, 0, 0), iterations=60, bailout=1e4)
    n, h, level, sb = 24, 0.125, 0.01, 4
    lo = np.array([-1.5, 0.5, -1.5])                       # y in [0.5, 3.5]: off the segment
    origins = np.array([[4, 2, 8]], np.int64)              # x = -1.5 + (4..12) h in [-1, 0]
    subs = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], np.int64)
    slots = np.zeros(len(subs), np.int64)
    vals = {}
    import numba
    n_threads = numba.get_num_threads()
    numba.set_num_threads(1)     # a shared sample is evaluated once unless two threads race to it
    try:
        for fault in (None, (mode, -0.5, 0.5)):
            P = pack_julia(j, fault=fault)
            for name, ev_fn in (("packet", KP.eval_subblocks), ("scalar", G.eval_subblocks)):
                v = np.full((1, 2 * sb + 1, 2 * sb + 1, 2 * sb + 1), np.nan, np.float32)
                ev = np.zeros(len(subs), np.int64)
                ev_fn(v, origins, slots, subs, sb, lo, h, n, level, 1e-3 * h, P, ev)
                assert not np.isnan(v).any() and ev.sum() == v.size
                vals[fault is None, name] = v[0]
    finally:
        numba.set_num_threads(n_threads)
    x = lo[0] + (origins[0, 0] + np.arange(2 * sb + 1)) * h
    inj = (x >= -0.5) & (x <= 0.5)
    assert inj.sum() >= 4 and np.all(vals[True, "packet"] > 0)      # no fault: all outside
    assert np.all(vals[False, "packet"][inj] == np.float32(-level))
    assert np.array_equal(vals[False, "packet"][~inj], vals[True, "packet"][~inj])
    for fault in (True, False):
        assert np.array_equal(vals[fault, "packet"], vals[fault, "scalar"])


def test_wide_vectors_are_an_opt_in_of_the_process():
    """prefer_512_bit sets NUMBA_CPU_FEATURES (host features, -prefer-256-bit) only on an
    AVX-512 host, only when unset and only before numba is imported; importing the
    library leaves numba's configuration alone."""
    import os
    import subprocess
    import sys
    from conftest import ROOT
    from qjulia.fractal import simd
    feats = simd.wide_features()
    assert feats is None or ("+avx512f" in feats.split(",") and feats.endswith(",-prefer-256-bit"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CPU_FEATURES"}
    env["PYTHONPATH"] = str(ROOT)

    def run(code):
        return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                              check=True).stdout.split()

    # the library imports numba and sets nothing; afterwards the opt-in is refused
    assert run("import os, qjulia.fractal.packets, qjulia.march.tracer; from qjulia.fractal.simd import "
               "prefer_512_bit as p; e = {}; print(os.environ.get('NUMBA_CPU_FEATURES'), p(e), len(e))") \
        == ["None", "False", "0"]
    # before numba: set on an AVX-512 host, and a user's own setting wins
    assert run("from qjulia.fractal.simd import prefer_512_bit as p; e = {}; "
               "print(p(e), e.get('NUMBA_CPU_FEATURES'), p({'NUMBA_CPU_FEATURES': 'x'}))") \
        == [str(feats is not None), str(feats), "False"]


def test_run_hands_every_task_once_to_the_pool_and_reports_progress(monkeypatch):
    """_run on the persistent pool: every task runs once (on more than one thread), progress
    counts the finished tasks up to all of them in the calling thread, a task's exception is
    raised in the caller after the others finished, and the pool serves the next call."""
    import threading
    import time
    monkeypatch.setattr(KP, "get_num_threads", lambda: 3)
    seen, threads, lock = [], set(), threading.Lock()

    def task(tk, out):
        time.sleep(0.002)
        with lock:
            seen.append(tk)
            threads.add(threading.get_ident())
        out[tk] += 1

    for _ in range(2):
        seen.clear()
        out = np.zeros(40, np.int64)
        steps = []
        KP._run(task, 40, out, progress=lambda k, n: steps.append((k, n, threading.get_ident())))
        assert sorted(seen) == list(range(40)) and np.all(out == 1)
        assert len(threads) > 1
        ks = [k for k, _, _ in steps]
        assert ks == sorted(ks) and ks[-1] <= 40 and len(ks) > 0
        assert {n for _, n, _ in steps} == {40} and {t for _, _, t in steps} == {threading.get_ident()}

    def bad(tk, out):
        if tk == 7:
            raise ValueError("task 7")
        out[tk] += 1

    out = np.zeros(20, np.int64)
    with pytest.raises(ValueError, match="task 7"):
        KP._run(bad, 20, out)
    assert KP._POOL.workers >= 2


def test_grid_points_round_as_numpy_inside_a_contracting_kernel():
    """The mesher's grid coordinates lo + i h, computed by _grid_point inside a kernel compiled
    as the packet kernels are (fastmath {'contract'}: LLVM inlines the helper and may fuse its
    product and sum into an FMA), equal numpy's two roundings bit for bit; the same expression
    written in such a kernel is contracted (about a third of these coordinates differ), so the
    comparison can fail (where the CPU has FMA, as CI's has; without it the control is skipped
    after the comparison)."""
    opts = {**KP._OPTS, "cache": False}

    @njit(**opts)
    def helper(lo, idx, h, out):
        for k in range(idx.shape[0]):
            out[k] = KP._grid_point(lo[k % 3], idx[k], h)

    @njit(**opts)
    def inline(lo, idx, h, out):
        for k in range(idx.shape[0]):
            out[k] = lo[k % 3] + idx[k] * h

    lo = -np.random.default_rng(1).uniform(1.0, 2.0, 3)
    idx = np.arange(4097, dtype=np.int64)
    h = 3.0 / 257
    want = lo[idx % 3] + idx * h
    got, fused = np.empty(idx.size), np.empty(idx.size)
    helper(lo, idx, h, got)
    inline(lo, idx, h, fused)
    assert np.array_equal(got, want)
    if not (fused != want).any():                       # a CPU without FMA has nothing to contract
        pytest.skip("no FMA on this CPU: the control cannot show contraction")
    assert (fused != want).mean() > 0.05                 # the kernels' flags do contract this expression


def test_hit_shadows_refuse_rows_outside_the_points():
    """The one-call kernel reads at[] without bounds checks: rows outside the points (or fewer
    normals than points) are refused before it runs, as np.take refuses them in the twin."""
    from qjulia.march.tracer import hit_shadow_visibility
    P = pack_julia(Julia(c=(-0.2, 0.8, 0, 0), iterations=12))
    pts, nrm = np.full((4, 3), 2.0), np.tile([0.0, 0.0, 1.0], (4, 1))
    kw = dict(offset=1e-3, eps=1e-3, soft=True)
    assert hit_shadow_visibility(pts, nrm, np.arange(4), [[0, 0, 1]], P, 2.0, **kw).shape == (1, 4)
    for bad in ([4], [-1]):
        for backend in ("numba", "numpy"):
            with pytest.raises(IndexError):
                hit_shadow_visibility(pts, nrm, np.array(bad), [[0, 0, 1]], P, 2.0, backend=backend, **kw)
    with pytest.raises(ValueError, match="normals"):
        hit_shadow_visibility(pts, nrm[:3], np.arange(3), [[0, 0, 1]], P, 2.0, **kw)


def test_the_pool_does_not_keep_a_finished_jobs_arrays_alive():
    # a helper thread used to hold its last job (and so every array of the last _run) until
    # the next job: on a mesh job, the marching cubes' output and the sampled field (~470 MB at 1024)
    import gc
    import threading
    import weakref

    a = np.zeros(1000)
    ref = weakref.ref(a)
    ran = []

    def work(x=a):
        ran.append(threading.get_ident())

    KP._POOL.helpers(1)
    done = threading.Semaphore(0)
    KP._POOL.jobs.put((work, done))
    del work, a
    done.acquire()
    gc.collect()
    assert ran and ran[0] != threading.get_ident()
    assert ref() is None
