"""Non-finite DE in the mesher's signed field, and the normal of hits that have no gradient."""
import numpy as np
import pytest

from qjulia.fractal.params import FAULT_INF, FAULT_NAN, pack_julia
from qjulia.march.camera import PinholeCamera
from qjulia.march.tracer import trace
from qjulia.meshing.sampling import Grid, sample_dense, sample_sparse
from qjulia.scene import Julia, RenderSettings

SEGMENT = Julia(c=(-2.0, 0, 0, 0), iterations=60, bailout=1e4)   # the set is the segment [-2, 2] of the x axis


@pytest.mark.parametrize("mode", [FAULT_NAN, FAULT_INF], ids=["nan", "inf"])
def test_grid_field_non_finite_is_inside(mode):
    """Samples farther than the level from the segment are outside (f > 0); with the DE forced
    to NaN / +inf in the slab |x| <= 0.5 every inner sample there is inside (f < 0)."""
    g = Grid.cube(2.5, 20)
    level = 0.05
    ax = g.lo[0] + np.arange(21) * g.h
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    inner = np.zeros(X.shape, bool)
    inner[1:-1, 1:-1, 1:-1] = True
    far = inner & (np.hypot(Y, Z) > 0.3)
    slab = inner & (np.abs(X) <= 0.5)
    free = sample_dense(g, pack_julia(SEGMENT), level)
    assert np.all(free[far] > 0) and slab.sum() > 50
    f = sample_dense(g, pack_julia(SEGMENT, fault=(mode, -0.5, 0.5)), level)
    assert np.all(f[slab] < 0)
    assert np.array_equal(f[~slab], free[~slab])


@pytest.mark.parametrize("backend", ["numba", "scalar"])
@pytest.mark.parametrize("mode", [FAULT_NAN, FAULT_INF], ids=["nan", "inf"])
def test_sparse_field_non_finite_is_inside(mode, backend):
    """The sparse sampler's kernels (packet and scalar) give the same rule: every sample it
    evaluates in the faulted slab |x| <= 0.5 (away from the outer layer) is inside."""
    g = Grid.cube(2.5, 32)
    sf = sample_sparse(g, pack_julia(SEGMENT, fault=(mode, -0.5, 0.5)), 0.05, backend=backend)
    m = sf.values.shape[1]
    ar = np.arange(m)
    idx = sf.origins[:, None, None, None, :] + np.stack(np.meshgrid(ar, ar, ar, indexing="ij"), -1)[None]
    x = g.lo[0] + idx[..., 0] * g.h
    inner = np.all((idx > 0) & (idx < g.n), axis=-1)
    in_slab = inner & (np.abs(x) <= 0.5)
    evaluated = sf.values != np.float32(g.h)          # samples never evaluated hold the placeholder h
    sel = in_slab & evaluated
    assert sel.sum() > 50
    assert np.all(sf.values[sel] < 0)


@pytest.mark.parametrize("backend", ["numba", "scalar", "numpy"])
def test_hits_without_a_gradient_face_the_eye(backend):
    """An eye inside the c = 0 ball: every ray hits at t = 0, where |q_n| -> 0 has no usable
    gradient, so the normal is the reversed ray direction (facing the eye): in the packet
    kernel of the hits (numba) and in the tracer's own fallback (the others)."""
    j = Julia(c=(0, 0, 0, 0), iterations=10)
    cam = PinholeCamera.look_at((0, 0, 0.2), (0, 1, 0.2), (0, 0, 1), 40, 8, 8)
    hits, _ = trace(cam, j, RenderSettings(), backend=backend)
    assert hits.hit.all() and np.all(hits.t == 0)
    assert np.allclose(hits.normal, -cam.rays(), atol=1e-12)
