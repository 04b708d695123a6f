import numpy as np
import pytest

from qjulia.fractal import kernels as K
from qjulia.fractal.classify import escape_radius, is_dust
from qjulia.fractal.reference import orbit
from qjulia.scene import Julia
from qjulia.fractal.params import pack_julia

PRESETS_CONNECTED = [(-0.2, 0.8, 0, 0), (-1, 0.2, 0, 0), (-0.2, 0.4, -0.4, -0.4),
                     (-0.213, -0.041, -0.563, -0.560), (-0.04, 0, 0.72, 0),
                     (0.07246, 0.0145, 0.0145, 0.52), (-1, 0, 0, 0)]
PRESETS_DUST = [(-0.291, -0.399, 0.339, 0.437), (0.18, 0.88, 0.24, 0.16)]


def kernel_de(julia, pts, iterations=None):
    P = pack_julia(julia, iterations)
    d = np.empty(len(pts)); n = np.empty(len(pts), np.int64); t = np.empty(len(pts))
    K.de_points(np.ascontiguousarray(pts), P, d, n, t)
    return d, n, t


@pytest.mark.parametrize("julia", [
    Julia(c=(-0.2, 0.8, 0, 0), iterations=12),
    Julia(c=(-0.213, -0.041, -0.563, -0.560), iterations=40, bailout=1e3),
    Julia(c=(-1, 0.2, 0, 0), slice=0.2, basis=[[0.8, 0, 0, 0.6], [0, 1, 0, 0], [0, 0, 1, 0]]),
    Julia(c=(0.18, 0.88, 0.24, 0.16), iterations=8, bailout=4.0),
], ids=["classic", "deep", "rotated-slice", "dust"])
def test_kernel_matches_numpy_twin(julia):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-1.6, 1.6, (20000, 3))
    d, n, t = kernel_de(julia, pts)
    origin, basis = julia.frame
    d2, n2, t2 = orbit(pts, julia.c, origin, basis, julia.iterations, julia.bailout)
    assert np.array_equal(n, n2)
    pos = d2 > 0
    assert np.array_equal(d > 0, pos)
    assert np.max(np.abs(d[pos] - d2[pos]) / d2[pos]) < 1e-9
    assert np.allclose(t, t2, rtol=1e-9)


@pytest.mark.parametrize("backend", ["numba", "scalar", "numpy"])
def test_c0_oracle(backend):
    """c = 0: DE(p) = 0.5 |p| ln|p| exactly (to rounding) outside the unit ball, 0 inside,
    for the packet kernels (with their inlined log), the scalar kernels and the twins."""
    from qjulia.march.tracer import point_values
    j = Julia(c=(0, 0, 0, 0), iterations=30, bailout=1e3)
    rng = np.random.default_rng(2)
    v = rng.normal(size=(5000, 3))
    r = rng.uniform(1.001, 3.0, 5000)
    pts = v / np.linalg.norm(v, axis=1, keepdims=True) * r[:, None]
    d, _, _ = point_values(pts, pack_julia(j), backend=backend)
    exact = 0.5 * r * np.log(r)
    assert np.max(np.abs(d - exact) / exact) < 1e-12
    inside = pts / r[:, None] * 0.9
    assert np.all(point_values(inside, pack_julia(j), backend=backend)[0] == 0)


def test_escape_radius():
    assert escape_radius((0, 0, 0, 0)) == 1.0
    assert abs(escape_radius((-2, 0, 0, 0)) - 2.0) < 1e-15


@pytest.mark.parametrize("c", PRESETS_CONNECTED)
def test_connected_presets(c):
    assert not is_dust(c)


@pytest.mark.parametrize("c", PRESETS_DUST)
def test_dust_presets(c):
    assert is_dust(c)


def test_critical_point_gives_no_nan_or_inf():
    # the origin's orbit starts at q = 0: the running derivative is 0 from the first step
    for c in PRESETS_DUST + PRESETS_CONNECTED:
        j = Julia(c=c, iterations=50, bailout=1e3)
        pts = np.array([[0.0, 0.0, 0.0], [1e-300, 0, 0], [1e-12, 0, 0]])
        d, _, _ = kernel_de(j, pts)
        assert np.all(np.isfinite(d)) and np.all(d >= 0)


def test_high_iterations_do_not_overflow():
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=1000, bailout=1e6)
    rng = np.random.default_rng(3)
    pts = rng.uniform(-1.5, 1.5, (4000, 3))
    d, n, t = kernel_de(j, pts)
    assert np.all(np.isfinite(d)) and np.all(d >= 0) and np.all(np.isfinite(t))
    origin, basis = j.frame
    d2 = orbit(pts, j.c, origin, basis, 1000, 1e6)[0]
    assert np.all(np.isfinite(d2))


def quaternion_oracle_de(pts, julia, iterations=None):
    """DE by the quaternion algebra itself (Crane 2005): q <- q*q + c and the full
    quaternion derivative q' <- 2 q q', then 0.5 |q| ln|q| / |q'| on escape. Independent
    of the kernels' squared-norm shortcut (dr^2 <- 4 |q|^2 dr^2)."""
    from oracles.quaternion import qmul, qnorm2, qsquare
    origin, basis = julia.frame
    q = origin + np.asarray(pts, float) @ basis
    dq = np.zeros_like(q)
    dq[:, 0] = 1.0
    c = np.asarray(julia.c, float)
    bail2 = julia.bailout ** 2
    it = julia.iterations if iterations is None else iterations
    live = qnorm2(q) <= bail2
    n = np.zeros(len(q), np.int64)
    for _ in range(it):
        if not live.any():
            break
        dq[live] = 2.0 * qmul(q[live], dq[live])
        q[live] = qsquare(q[live]) + c
        n[live] += 1
        live &= qnorm2(q) <= bail2
    r = np.sqrt(qnorm2(q))
    out = np.zeros(len(q))
    esc = r * r > bail2
    out[esc] = 0.5 * r[esc] * np.log(r[esc]) / np.sqrt(qnorm2(dq[esc]))
    return out, n


@pytest.mark.parametrize("julia", [
    Julia(c=(-0.2, 0.8, 0, 0), iterations=12),
    Julia(c=(-0.2, 0.4, -0.4, -0.4), iterations=20, bailout=1e3),
    Julia(c=(-1, 0.2, 0, 0), slice=0.2, basis=[[0.8, 0, 0, 0.6], [0, 1, 0, 0], [0, 0, 1, 0]]),
], ids=["classic", "4d-c", "rotated-slice"])
def test_kernel_matches_quaternion_algebra_oracle(julia):
    rng = np.random.default_rng(11)
    pts = rng.uniform(-1.6, 1.6, (4000, 3))
    d, n, _ = kernel_de(julia, pts)
    d2, n2 = quaternion_oracle_de(pts, julia)
    assert np.array_equal(n, n2)
    esc = d2 > 0
    assert np.array_equal(d > 0, esc)
    assert np.max(np.abs(d[esc] - d2[esc]) / d2[esc]) < 1e-9
