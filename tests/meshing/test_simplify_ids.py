"""simplify_qem renumbers the vertices for its seam pass (the ones the live faces use):
unused input vertices, their order and the slab count change nothing but the ids."""
import numpy as np
import pytest

from qjulia.meshing import simplify as S
from qjulia.meshing.extract import mesh_dense


def _torus(n=44):
    R, r, half = 0.9, 0.35, 1.5
    x = np.linspace(-half, half, n + 1) + 0.01234
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    v, f = mesh_dense((np.sqrt((np.sqrt(X * X + Y * Y) - R) ** 2 + Z * Z) - r).astype(np.float32))
    return v * (2 * half / n) - half, np.ascontiguousarray(f, np.int32)


@pytest.mark.parametrize("bricks", [1, 3])
@pytest.mark.parametrize("settings", [S.SimplifySettings(target_faces=1500),
                                      S.SimplifySettings(max_cost=1e-4, max_dist=0.02)])
def test_unused_vertices_change_nothing_but_the_ids(bricks, settings):
    v, f = _torus()
    rng = np.random.default_rng(4)
    nv = v.shape[0]
    pad = 2 * nv
    slots = np.sort(rng.choice(pad, nv, replace=False))   # where the real vertices go among unused ones
    vp = rng.uniform(v.min(axis=0), v.max(axis=0), (pad, 3))   # unused ones in the bounds (the slabs' axis is the longest side)
    vp[slots] = v
    fp = slots[f].astype(np.int32)
    lock = rng.random(nv) < 0.02
    lockp = np.zeros(pad, bool)
    lockp[slots] = lock
    a_v, a_f, a = S.simplify_qem(v, f, settings, locked=lock, bricks=bricks)
    b_v, b_f, b = S.simplify_qem(vp, fp, settings, locked=lockp, bricks=bricks)
    assert a["faces"] < f.shape[0] // 2
    assert np.array_equal(a_v, b_v) and np.array_equal(a_f, b_f)
    assert np.array_equal(slots[a["source"]], b["source"])
    assert np.array_equal(a["vertex_map"], b["vertex_map"][slots])
    assert a["locked"] == b["locked"] and a["collapses"] == b["collapses"]
    moved = ~lock[a["source"]]
    assert np.array_equal(a_v[~moved], v[a["source"][~moved]])   # a locked vertex keeps its position
    assert (b["vertex_map"][slots] < b_v.shape[0]).all() and (b["vertex_map"][slots] >= 0).all()


@pytest.mark.parametrize("bricks", [1, 3])
def test_an_open_piece_reports_its_boundary_locked(bricks):
    """The seam pass locks the vertices on boundary edges in its own ids; info["locked"]
    counts them with the input's locks (a torus with a band of faces cut away)."""
    v, f = _torus()
    c = v[f].mean(axis=1)
    f = np.ascontiguousarray(f[~((c[:, 0] > 0.3) & (c[:, 0] < 0.5))])
    rng = np.random.default_rng(5)
    lock = rng.random(v.shape[0]) < 0.02
    edge = S.boundary_vertices(f, v.shape[0])
    assert edge.sum() > 50
    _, _, info = S.simplify_qem(v, f, S.SimplifySettings(target_faces=1500), locked=lock, bricks=bricks)
    assert info["locked"] == int((lock | edge).sum())
