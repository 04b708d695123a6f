"""Distances to the converged surface (qjulia.validate.surface) against the c = 0 oracle: the
set at N iterations of q <- q^2 is the ball |x| <= r_N = bailout ** (2 ** -N) exactly, so
boundary points lie at r_N, a sphere's vertices are ||v| - r_N| from it, and a sphere mesh
of radius R is |R - r_N| from it less its facets' sag."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from qjulia.scene import Julia
from qjulia.validate import surface as S


def ball(n):
    return Julia(c=(0.0, 0.0, 0.0, 0.0), iterations=n, bailout=16.0), 16.0 ** (2.0 ** -n)


@pytest.mark.parametrize("n", [4, 12])
def test_inside_and_boundary_points_on_the_ball(n):
    j, r = ball(n)
    rng = np.random.default_rng(1)
    p = rng.uniform(-1.5, 1.5, (4000, 3))
    assert (S.inside(p, j, n) == (np.linalg.norm(p, axis=1) <= r)).all()
    b = S.boundary_points(j, n, 1.6, 0.02, rays=500, seed=2)
    assert len(b) == 500                                   # every ray aims inside the ball: all meet it
    assert np.abs(np.linalg.norm(b, axis=1) - r).max() < 1e-10
    # from many directions: the points cover the sphere (no hemisphere left out)
    u = b / np.linalg.norm(b, axis=1, keepdims=True)
    assert (u.max(axis=0) > 0.9).all() and (u.min(axis=0) < -0.9).all()


@pytest.mark.parametrize("scale", [1.05, 0.9])
def test_vertex_distances_outside_and_inside(scale):
    j, r = ball(12)
    m = trimesh.creation.icosphere(3)
    v = m.vertices * scale * r
    d = S.vertex_distances(v, v, j, 12, reach=0.2, step=0.004)
    assert d == pytest.approx(np.full(len(v), abs(scale - 1) * r), abs=1e-9)
    # a normal along the tangent finds no crossing: the axis directions do (-x here)
    tv = np.array([[1.05 * r, 0.0, 0.0]])
    got = S.vertex_distances(tv, np.array([[0.0, 1.0, 0.0]]), j, 12, reach=0.2, step=0.004)
    assert got[0] == pytest.approx(0.05 * r, abs=1e-9)
    # out of reach along the normal, the nearest boundary point given is the bound
    far = S.vertex_distances(v[:5], v[:5], j, 12, reach=0.01, step=0.004, surface=np.array([[r, 0.0, 0.0]]))
    assert far == pytest.approx(np.linalg.norm(v[:5] - [r, 0.0, 0.0], axis=1), abs=1e-12)


def test_surface_errors_of_a_sphere_mesh_in_mm():
    j, r = ball(12)
    m = trimesh.creation.icosphere(4)
    R = 1.03 * r
    v_mm = m.vertices * R * 7.0                          # 7 mm per scene unit
    res = SimpleNamespace(vertices=v_mm, faces=m.faces, to_scene=lambda v: v / 7.0,
                          stats={"iterations": 12, "scale_mm_per_unit": 7.0, "resolution": 64})
    e = S.surface_errors(res, j, rays=3000)
    # an upper bound: along the area-weighted vertex normals (a hair off the radius), never under
    exact = (R - r) * 7.0
    assert exact - 1e-9 <= e["mesh_to_surface_max_mm"] <= exact * (1 + 1e-4)
    tri = m.vertices[m.faces] * R
    sag = R - np.linalg.norm(tri.mean(axis=1), axis=1).min()     # below the facet centres at most
    assert (R - r - sag) * 7.0 - 1e-9 <= e["surface_to_mesh_max_mm"] <= (R - r) * 7.0 + 1e-9
    assert e["max_mm"] == max(e["mesh_to_surface_max_mm"], e["surface_to_mesh_max_mm"])
    assert e["ray_points"] == 3000 and e["surface_points"] > 3000 and e["iterations"] == 12


def test_refine_tightens_a_bound_the_normal_and_axes_miss():
    """A vertex outside the ball on its diagonal with a tangent normal: the normal never
    crosses, the axes cross far off the nearest point; the sphere of directions finds it to
    within 5 % (an upper bound still)."""
    j, r = ball(12)
    u = np.array([[1.0, 1.0, 1.0]]) / math.sqrt(3.0)
    v = 1.1 * r * u
    tangent = np.array([[1.0, -1.0, 0.0]])
    loose = S.vertex_distances(v, tangent, j, 12, reach=2.0, step=0.004)[0]
    tight = S.vertex_distances(v, tangent, j, 12, reach=2.0, step=0.004, refine_above=0.0)[0]
    exact = 0.1 * r
    assert loose > 1.5 * exact
    assert exact - 1e-9 <= tight <= 1.05 * exact


def _oracle_inside(p, julia):
    """Escape test written out here: q = origin + p . basis, q <- q^2 + c (quaternion square)."""
    o, b = (np.asarray(x, np.float64) for x in julia.frame)
    q = o + p @ b
    c = np.asarray(julia.c, np.float64)
    ok = (q * q).sum(1) <= julia.bailout ** 2
    for _ in range(int(julia.iterations)):
        w, x = q[:, :1], q[:, 1:]
        q = np.hstack([w * w - (x * x).sum(1, keepdims=True), 2 * w * x]) + c
        ok &= (q * q).sum(1) <= julia.bailout ** 2
        q[~ok] = 0.0
    return ok


def test_surface_errors_agree_with_a_brute_force_dense_sampling():
    """A small mesh of a bundled scene at the budget's level, against an independent oracle: a
    lattice of spacing h (a sixth of a voxel) over the mesh's box, every lattice edge that
    crosses the boundary bisected (a dense cloud of boundary points). The vertices' bounds
    are upper bounds of what the cloud says less h, and within 20 % of it (basilica at 40,
    the sixth of a voxel: 1.12 against 1.00 mm; a third of a voxel missed a filament); the surface-to-mesh max
    (a lower bound from samples) is under the cloud's plus h and at least 80 % of it."""
    import dataclasses
    from scipy.spatial import cKDTree
    from qjulia.meshing.distance import TriangleGrid
    from qjulia.meshing.pipeline import mesh
    from qjulia.scene import Scene
    from qjulia.validate.budget import with_budget_level
    sc = Scene.from_toml("examples/basilica.toml")
    sc = dataclasses.replace(sc, print=dataclasses.replace(sc.print, size_mm=60.0))
    res = mesh(with_budget_level(sc, 32), simplify=False)
    e = S.surface_errors(res, sc.julia, rays=2000)
    mm = res.stats["scale_mm_per_unit"]
    v = res.to_scene(res.vertices)
    f = np.asarray(res.faces, np.int64)
    h = res.voxel / 6
    lo, hi = v.min(0) - 3 * res.voxel, v.max(0) + 3 * res.voxel
    g = np.stack(np.meshgrid(*[np.arange(lo[k], hi[k] + h, h) for k in range(3)], indexing="ij"), -1)
    ins = _oracle_inside(g.reshape(-1, 3), sc.julia).reshape(g.shape[:3])
    cloud = []
    for ax in range(3):
        a, b = np.moveaxis(ins, ax, 0), np.moveaxis(g, ax, 0)
        m = a[1:] != a[:-1]
        pin = np.where(a[:-1][m][:, None], b[:-1][m], b[1:][m])
        pout = np.where(a[:-1][m][:, None], b[1:][m], b[:-1][m])
        for _ in range(40):
            mid = 0.5 * (pin + pout)
            k = _oracle_inside(mid, sc.julia)
            pin[k], pout[~k] = mid[k], mid[~k]
        cloud.append(0.5 * (pin + pout))
    cloud = np.concatenate(cloud)
    ms = cKDTree(cloud).query(v)[0].max() * mm
    sm = TriangleGrid(v, f).distances(cloud).max() * mm
    hm = h * mm
    assert ms - hm <= e["mesh_to_surface_max_mm"] <= 1.2 * ms, (e, ms, hm)
    assert 0.8 * sm <= e["surface_to_mesh_max_mm"] <= sm + hm, (e, sm, hm)
