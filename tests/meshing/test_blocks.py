"""Marching cubes over stacked blocks without an active mask: the atlas must not mesh the
cubes that straddle two stacked blocks, so a full tiling of the dense field into blocks gives
the dense mesh face for face."""
import numpy as np

from qjulia.fractal.params import pack_julia
from qjulia.meshing.extract import mesh_blocks, mesh_dense
from qjulia.meshing.sampling import Grid, sample_dense
from qjulia.scene import Julia


def test_full_tiling_without_active_mask_equals_dense():
    n, bs = 48, 8
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=10)
    g = Grid.cube(j.slice_radius * (1 + 6 / n), n)
    dense = sample_dense(g, pack_julia(j), 0.5 * g.h)
    idx = np.arange(0, n, bs)
    origins = np.array([(a, b, c) for a in idx for b in idx for c in idx], np.int64)
    values = np.stack([dense[a:a + bs + 1, b:b + bs + 1, c:c + bs + 1] for a, b, c in origins])
    vs, fs = mesh_blocks(origins, values, n, chunk=64)     # several blocks stacked per atlas
    vd, fd = mesh_dense(dense)
    assert fs.shape == fd.shape and vs.shape == vd.shape

    def cubes(v, f):
        c = np.floor(v[f].mean(axis=1)).astype(np.int64)
        return np.unique((c[:, 0] * (n + 2) + c[:, 1]) * (n + 2) + c[:, 2], return_counts=True)
    (ka, ca), (kb, cb) = cubes(vs, fs), cubes(vd, fd)
    assert np.array_equal(ka, kb) and np.array_equal(ca, cb)
