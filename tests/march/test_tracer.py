import math

import numpy as np
import pytest

from qjulia.march.camera import PinholeCamera
from qjulia.scene import Julia, RenderSettings
from qjulia.fractal.params import FAULT_INF, FAULT_NAN, HIT, MISS, pack_julia, trace_params
from qjulia.march.tracer import shadow_visibility, surface_normals, trace, trace_dirs


def cam(pos=(0, -3.2, 0.4), w=48, h=40, fov=40.0):
    return PinholeCamera.look_at(pos, (0, 0, 0), (0, 0, 1), fov, w, h)


@pytest.mark.parametrize("eps", ["pixel", 0.003])
def test_numba_tracer_matches_numpy_twin(eps):
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=10)
    rs = RenderSettings(epsilon=eps, max_steps=200)
    a, _ = trace(cam(), j, rs, backend="numba")
    b, _ = trace(cam(), j, rs, backend="numpy")
    for k in ("hit", "status", "steps", "iterations", "escape"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    m = a.hit
    assert np.allclose(a.t[m], b.t[m], rtol=1e-12, atol=0)
    assert np.allclose(a.trap, b.trap, rtol=1e-9)


def test_ball_depth_and_silhouette():
    j = Julia(c=(0, 0, 0, 0), iterations=20, bailout=1e3)
    eye = np.array([0.0, -3.2, 0.0])
    c = PinholeCamera.look_at(eye, (0, 0, 0), (0, 0, 1), 40.0, 201, 201)
    eps = 1e-4
    hits, _ = trace(c, j, RenderSettings(epsilon=eps, max_steps=2000), backend="numba")
    # the centre ray hits at |eye| - 1 within eps (the DE level set r ln r / 2 = eps lies at r ~ 1 + 2 eps)
    t_c = hits.t[100, 100]
    assert 0 <= (np.linalg.norm(eye) - 1.0) - t_c <= 3 * eps
    # silhouette radius vs the pinhole projection of the unit sphere
    d = np.linalg.norm(eye)
    r_px = c.focal_px * math.tan(math.asin(1.0 / d))
    area = hits.hit.sum()
    assert abs(math.sqrt(area / math.pi) - r_px) < 1.0
    row = hits.hit[100]
    half_width = row.sum() / 2
    assert abs(half_width - r_px) < 1.0


def test_normals_analytic_vs_central():
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=12)
    rs_a = RenderSettings(epsilon=1e-3, normals="analytic")
    hits, P = trace(cam(w=96, h=96), j, rs_a)
    pts = hits.position[hits.hit]
    na = surface_normals(pts, P, method="analytic")
    nc = surface_normals(pts, P, method="central", h=2e-4)
    assert not np.isnan(hits.normal).any()
    assert np.all(np.linalg.norm(na, axis=1) > 0.999)
    ang = np.degrees(np.arccos(np.clip(np.sum(na * nc, axis=1), -1, 1)))
    assert np.median(ang) < 0.2
    assert ang.max() < 1.0, np.percentile(ang, [50, 90, 99, 100])


def test_normals_face_the_viewer_on_c0():
    j = Julia(c=(0, 0, 0, 0), iterations=20)
    hits, _ = trace(cam(w=32, h=32), j, RenderSettings(epsilon=1e-4))
    p = hits.position[hits.hit]
    n = hits.normal[hits.hit]
    radial = p / np.linalg.norm(p, axis=1, keepdims=True)
    assert np.min(np.sum(n * radial, axis=1)) > 0.9999


def test_eye_inside_bounding_sphere_and_missing_rays():
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=10)
    # eye inside the bounding ball but outside the set: still hits, nothing NaN
    inside = cam(pos=(0, -1.55, 0.1), w=24, h=24, fov=60)
    hits, _ = trace(inside, j, RenderSettings())
    assert hits.hit.any() and not np.isnan(hits.t[hits.hit]).any()
    # looking away from the ball: every ray misses without a single DE evaluation
    away = PinholeCamera.look_at((0, -5, 0), (0, -10, 0), (0, 0, 1), 40, 16, 16)
    h2, _ = trace(away, j, RenderSettings())
    assert not h2.hit.any() and h2.steps.sum() == 0 and np.all(np.isinf(h2.t))


def test_eye_inside_the_set_hits_at_once():
    j = Julia(c=(0, 0, 0, 0), iterations=10)
    c = PinholeCamera.look_at((0, 0, 0.2), (0, 1, 0.2), (0, 0, 1), 40, 8, 8)
    hits, _ = trace(c, j, RenderSettings())
    assert hits.hit.all() and np.all(hits.t == 0) and np.all(hits.steps == 1)


SEGMENT = Julia(c=(-2.0, 0, 0, 0), iterations=60, bailout=1e4)   # the set is the segment [-2, 2] of the x axis


@pytest.mark.parametrize("mode", [FAULT_NAN, FAULT_INF], ids=["nan", "inf"])
@pytest.mark.parametrize("backend", ["numba", "scalar", "numpy"])
def test_non_finite_de_is_a_hit_at_the_right_depth(mode, backend):
    """A ray that passes 1.0 from the segment misses it; with the DE forced to NaN / +inf in the
    slab -0.5 <= x <= 0.5 it must hit, and at a sample inside the slab (steps are <= 0.55 there)."""
    eye = np.array([-3.0, 1.0, 0.0])
    dirs = np.array([[1.0, 0.0, 0.0]])
    T = trace_params(SEGMENT, 1e-3, 0.0, 0.5, 0.0, 500)
    t, status, *_ = trace_dirs(eye, dirs, pack_julia(SEGMENT), T, backend=backend)
    assert status[0] == MISS and np.isinf(t[0])                   # control: no fault, no hit
    P = pack_julia(SEGMENT, fault=(mode, -0.5, 0.5))
    t, status, *_ = trace_dirs(eye, dirs, P, T, backend=backend)
    assert status[0] == HIT
    assert -0.5 <= eye[0] + t[0] <= 0.5, eye[0] + t[0]


@pytest.mark.parametrize("mode", [FAULT_NAN, FAULT_INF], ids=["nan", "inf"])
@pytest.mark.parametrize("backend", ["numba", "scalar", "numpy"])
def test_non_finite_de_occludes_shadow_rays(mode, backend):
    """A shadow ray crossing the faulted slab is blocked (visibility 0), never lit."""
    pts = np.array([[-1.5, 1.0, 0.0]])
    light = np.array([1.0, 0.0, 0.0])
    free = shadow_visibility(pts, light, pack_julia(SEGMENT), 2.0, eps=1e-3, soft=False, backend=backend)
    assert free[0] == 1.0
    vis = shadow_visibility(pts, light, pack_julia(SEGMENT, fault=(mode, -0.5, 0.5)), 2.0, eps=1e-3, soft=False,
                            backend=backend)
    assert vis[0] == 0.0


@pytest.mark.parametrize("backend", ["numba", "scalar", "numpy"])
def test_critical_point_de_is_exactly_zero(backend):
    """The origin's orbit starts at q = 0, so |q'| = 0 and the DE formula gives +inf for dust c
    (the orbit escapes): the documented value is 0, a hit. Connected c: the orbit stays
    bounded, DE = 0 too."""
    from qjulia.march.tracer import point_values
    for c in [(-0.291, -0.399, 0.339, 0.437), (0.18, 0.88, 0.24, 0.16), (-0.2, 0.8, 0, 0)]:
        j = Julia(c=c, iterations=40, bailout=1e3)
        d, n, _ = point_values(np.zeros((1, 3)), pack_julia(j), backend=backend)
        assert d[0] == 0.0, (c, d[0])


def test_grazing_rays_are_bounded_with_pixel_epsilon():
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=12)
    rs = RenderSettings(epsilon="pixel", max_steps=100000)
    hits, _ = trace(cam(w=128, h=128), j, rs)
    assert hits.steps.max() < 2000
    assert (hits.status == 2).sum() == 0
