import dataclasses
import math

import numpy as np
import pytest

from qjulia import Scene
from qjulia.meshing.extract import mesh_blocks, mesh_dense, weld
from qjulia.meshing.pipeline import mesh, mesh_grid, mesh_level
from qjulia.meshing.repair import check_mesh, signed_volume
from qjulia.meshing.sampling import Grid, sample_dense, sample_sparse
from qjulia.scene import Julia, MeshSettings
from qjulia.fractal.params import pack_julia


def sparse_and_dense(julia, n, half=None, level=None):
    P = pack_julia(julia)
    g = Grid.cube(half or julia.slice_radius * (1 + 6 / n), n)
    lev = 0.5 * g.h if level is None else level
    sf = sample_sparse(g, P, lev)
    vs, fs = mesh_blocks(sf.origins, sf.values, n, active=sf.active)
    vd, fd = mesh_dense(sample_dense(g, P, lev))
    return (vs, fs), (vd, fd), sf.stats, g


@pytest.mark.parametrize("julia,n", [
    (Julia(c=(0, 0, 0, 0), iterations=12), 96),
    (Julia(c=(-1, 0.2, 0, 0), iterations=12), 128),
    (Julia(c=(-0.2, 0.8, 0, 0), iterations=24), 160),   # nested shells thinner than the grid
], ids=["ball", "basilica", "thin-shells"])
def test_sparse_equals_dense(julia, n):
    (vs, fs), (vd, fd), st, g = sparse_and_dense(julia, n)
    assert fs.shape == fd.shape and vs.shape == vd.shape
    a = vs[np.lexsort(np.round(vs, 2).T)]
    b = vd[np.lexsort(np.round(vd, 2).T)]
    # same vertex set up to the float32 rounding of scikit-image's output (< 2e-3 voxel)
    from scipy.spatial import cKDTree
    d1, _ = cKDTree(vd).query(vs)
    d2, _ = cKDTree(vs).query(vd)
    assert max(d1.max(), d2.max()) < 2e-3
    assert st["de_evals"] < g.dense_samples
    # and the same faces: per-cube face counts agree
    def cube_hist(v, f):
        c = np.floor(v[f].mean(axis=1)).astype(np.int64)
        k = (c[:, 0] * (n + 2) + c[:, 1]) * (n + 2) + c[:, 2]
        return np.unique(k, return_counts=True)
    ka, ca = cube_hist(vs, fs)
    kb, cb = cube_hist(vd, fd)
    assert np.array_equal(ka, kb) and np.array_equal(ca, cb)


def test_sparse_cost_grows_like_the_surface():
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=10)
    ev = []
    ns = (64, 128, 256)
    for n in ns:
        g = Grid.cube(1.5, n)
        ev.append(sample_sparse(g, pack_julia(j), 0.5 * g.h).stats["de_evals"])
    slope = np.polyfit(np.log(ns), np.log(ev), 1)[0]
    assert 1.6 < slope < 2.4, slope


def test_ball_volume_and_area_one_sided():
    s = Scene(julia=Julia(c=(0, 0, 0, 0), iterations=12), mesh=MeshSettings(resolution=96))
    res = mesh(s, simplify=False)
    level = res.level
    # exact surface: 0.5 r ln r = level
    r = 1.0
    for _ in range(60):
        r -= (0.5 * r * math.log(r) - level) / (0.5 * math.log(r) + 0.5)
    v_exact = 4 / 3 * math.pi * r ** 3
    a_exact = 4 * math.pi * r ** 2
    vol = res.stats["volume_scene"]
    area = res.stats["area"] / res.scale ** 2
    # marching cubes on a convex field puts vertices inside: it underestimates
    assert 0.0 <= (v_exact - vol) / v_exact < 0.01, (vol, v_exact)
    assert -0.002 <= (a_exact - area) / a_exact < 0.01, (area, a_exact)


def analytic_mesh(f, n=64, half=1.5):
    x = np.linspace(-half, half, n + 1)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    vals = f(X, Y, Z).astype(np.float32)
    v, fc = mesh_dense(vals)
    h = 2 * half / n
    return v * h - half, fc


def test_sphere_sdf_underestimates():
    v, f = analytic_mesh(lambda x, y, z: np.sqrt(x * x + y * y + z * z) - 1.0)
    assert check_mesh(v, f).ok
    vol = signed_volume(v, f)
    exact = 4 / 3 * math.pi
    assert 0 <= (exact - vol) / exact < 0.005


def test_torus_sdf_volume():
    R, r = 0.9, 0.35
    v, f = analytic_mesh(lambda x, y, z: np.sqrt((np.sqrt(x * x + y * y) - R) ** 2 + z * z) - r)
    chk = check_mesh(v, f)
    assert chk.ok
    exact = 2 * math.pi ** 2 * R * r * r
    assert abs(signed_volume(v, f) - exact) / exact < 0.01


def test_weld_merges_shared_edge_vertices_only():
    v = np.array([[0.5, 0, 0], [0.5, 0, 0], [0, 0.25, 0], [0.3, 0.6, 0.2]])
    f = np.array([[0, 2, 3], [1, 3, 2]])
    vu, fu = weld(v, f, 4)
    assert vu.shape[0] == 3 and fu[0, 0] == fu[1, 0]


def test_level_and_bounds():
    s = Scene()
    g = mesh_grid(s, 128)
    assert g.n == 128 and -g.lo[0] > s.julia.slice_radius
    assert math.isclose(mesh_level(s, g), 0.5 * g.h)
    # a minimum thickness thickens the thin parts only: the level and the grid stay put
    thick = dataclasses.replace(s, print=dataclasses.replace(s.print, min_thickness_mm=2.0, size_mm=80.0))
    assert mesh_level(thick, g) == mesh_level(s, g)
    assert np.array_equal(mesh_grid(thick, 128).lo, g.lo) and mesh_grid(thick, 128).h == g.h
