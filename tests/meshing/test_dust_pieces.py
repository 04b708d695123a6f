"""Dust piece counts against an independent count: connected components of the dense
voxelisation of the same field (scipy.ndimage.label), not the mesh's own components.

Marching cubes joins two inside samples that share a grid edge and may or may not join
two that touch only diagonally, so the number of solid pieces in the mesh lies between
the 26-connected and the 6-connected component counts of the inside samples. The
scenes are chosen with different counts, so a constant count fails.
"""
import re

import numpy as np
import pytest
from scipy import ndimage

from qjulia import Scene
from qjulia.fractal import reference as ref
from qjulia.meshing.pipeline import mesh, mesh_grid, mesh_level
from qjulia.scene import Julia, MeshSettings


def dust_scene(c, n, level_voxels):
    julia = Julia(c=c, iterations=12, bailout=16.0)
    h = mesh_grid(Scene(julia=julia), n).h
    return Scene(julia=julia, mesh=MeshSettings(resolution=n, level=level_voxels * h, keep="all",
                                                 min_component_faces=0))


def voxel_pieces(scene):
    """(26-connected, 6-connected) component counts of {DE - level < 0} on the mesh grid
    (outer layer outside, as the sampler forces it), with the numpy twin's DE."""
    n = scene.mesh.resolution
    g = mesh_grid(scene, n)
    level = mesh_level(scene, g)
    ax = g.lo[0] + np.arange(n + 1) * g.h
    pts = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1)
    with np.errstate(all="ignore"):
        inside = ref.de(pts, scene.julia) - level < 0
    inside[[0, -1]] = inside[:, [0, -1]] = inside[:, :, [0, -1]] = False
    return ndimage.label(inside, structure=np.ones((3, 3, 3)))[1], ndimage.label(inside)[1]


def reported_pieces(res):
    (w,) = [w for w in res.warnings if "dust" in w]
    return int(re.search(r"found (\d+) pieces", w).group(1))


#: odd resolutions: with an even one a sample lands exactly on the origin, the critical point,
#: whose DE is 0 by convention (|q'| = 0 there), so a one-voxel speck appears or not as the
#: last bit of that sample's coordinate falls (the default min_component_faces drops it)
CASES = [((-1.4, 0.3, 0.0, 0.0), 47, 0.25), ((-1.45, 0.35, 0.0, 0.0), 47, 0.25), ((-1.3, 0.45, 0.0, 0.0), 47, 0.25)]


@pytest.fixture(scope="module")
def counts():
    out = []
    for c, n, lv in CASES:
        s = dust_scene(c, n, lv)
        out.append((voxel_pieces(s), reported_pieces(mesh(s, simplify=False))))
    return out


@pytest.mark.parametrize("i", range(len(CASES)), ids=[f"c={c[0]},{c[1]}-n{n}-level{lv}" for c, n, lv in CASES])
def test_dust_piece_count_matches_the_voxel_components(counts, i):
    (lo, hi), got = counts[i]
    assert lo <= got <= hi, (got, lo, hi)


def test_piece_counts_differ_between_the_cases(counts):
    """The oracle's counts are not all equal, so one constant cannot pass every case."""
    assert len({lo for (lo, _), _ in counts}) >= 2 and min(lo for (lo, _), _ in counts) >= 3


def test_voids_are_not_pieces():
    """c = (0.18, 0.88, 0.24, 0.16) at 64: the solid at the half-voxel level has dozens of
    closed internal cavities. A cavity's surface is a mesh component of its own (negative
    volume) but not a piece of the set: the count must be the voxel count of solid pieces."""
    s = dust_scene((0.18, 0.88, 0.24, 0.16), 64, 0.5)
    lo, hi = voxel_pieces(s)
    res = mesh(s, simplify=False, dense=True)
    assert lo <= reported_pieces(res) <= hi, (reported_pieces(res), lo, hi)
