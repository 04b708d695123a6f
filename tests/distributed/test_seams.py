"""The brick simplifier (qjulia.distributed.bricks.simplify_piece, the project's QEM on an open
piece) and the seam pass, on a marching-cubes sphere cut open: the open rim and every locked
vertex stay exactly, the error measured here both ways is within the tolerance, and a
bricked job's seam pass brings the faces down to about the single-process count."""
import pytest
import numpy as np

from conftest import example_scene
from qjulia.distributed.bricks import _open_edges, simplify_piece
from qjulia.distributed.meshjob import mesh_bricked
from qjulia.meshing.distance import TriangleGrid, surface_samples
from qjulia.meshing.pipeline import mesh


def _open_sphere(n=48):
    from skimage.measure import marching_cubes
    ax = np.linspace(-1.2, 1.2, n)
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij")
    v, f, _, _ = marching_cubes(np.sqrt(x * x + y * y + z * z) - 1.0 + 0.05 * np.sin(7 * x) * np.cos(5 * y), 0.0)
    f = f[:, ::-1].astype(np.int32)          # outward
    c = v[f].mean(axis=1)
    f = f[c[:, 2] < 0.55 * n]                 # cut open above a plane
    used = np.unique(f)
    remap = np.full(v.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    return v[used].astype(np.float64), remap[f].astype(np.int32)


def test_open_piece_keeps_its_rim_and_locks_within_the_tolerance():
    v, f = _open_sphere()
    lock = v[:, 0] > 0.8 * v[:, 0].max()      # a locked band, as along a brick face
    tol = 0.15
    vs, fs, src, info = simplify_piece(v, f, tol, locked=lock)
    assert info["simplified"] and fs.shape[0] < 0.6 * f.shape[0]
    assert np.array_equal(_open_edges(src[fs], v.shape[0]), _open_edges(f, v.shape[0]))   # the rim, exactly
    kept = lock[src]
    assert np.array_equal(vs[kept], v[src[kept]]) and np.isin(np.flatnonzero(lock), src).all()
    d_raw = TriangleGrid(vs, fs).distances(v)
    d_back = TriangleGrid(v, f).distances(surface_samples(vs, fs))
    assert max(d_raw.max(), d_back.max()) <= tol
    assert max(info["hausdorff"]) <= tol


def test_a_tolerance_below_the_first_collapse_keeps_the_input():
    v, f = _open_sphere(32)
    vs, fs, src, info = simplify_piece(v, f, 1e-9)
    assert not info["simplified"] and vs is v and fs is f and np.array_equal(src, np.arange(v.shape[0]))


def test_the_seam_pass_simplifies_the_bands_to_about_the_single_process_faces():
    s = example_scene("classic", 128, size_mm=10.0)
    one = mesh(s)
    br = mesh_bricked(s, brick=32)
    seam = br.stats["bricks"]["seam"]
    assert seam["simplified"] and seam["faces_after"] < 0.6 * seam["faces_before"]
    assert max(seam["hausdorff"]) <= s.print.tolerance_mm and max(br.stats["hausdorff_mm"]) <= s.print.tolerance_mm
    assert br.stats["watertight"] and br.stats["faces"] <= 1.15 * one.stats["faces"]


def test_seam_tasks_on_a_cluster_equal_in_process_and_keep_the_error_both_ways(dask2):
    """The seam pass runs as tasks (cubes of the seam zone, two rounds) on a 2-worker
    LocalCluster: the same mesh as in one process (merged in cube order); measured here over
    the whole mesh against the raw mesh of one process, both ways: every raw vertex within
    the tolerance of the final mesh and every sample of the final mesh within it of the raw
    surface (the bricks' and the seam cubes' measurements add up to the job's bound)."""
    s = example_scene("classic", 128, size_mm=10.0)
    here = mesh_bricked(s, brick=32)
    there = mesh_bricked(s, engine=dask2, brick=32)
    assert np.array_equal(here.faces, there.faces) and np.array_equal(here.vertices, there.vertices)
    seam = there.stats["bricks"]["seam"]
    assert seam["simplified"] and len(seam["rounds"]) == 2 and all(r["cubes"] > 8 for r in seam["rounds"])
    assert max(seam["hausdorff"]) <= s.print.tolerance_mm and here.stats["watertight"]
    raw = mesh(s, simplify=False)
    k_mm = here.stats["simplify"]["k_mm"]

    def sim_mm(r):   # the simplifier's millimetres: scene units at the raw mesh's scale
        return (r.vertices - r.offset) / r.scale * k_mm
    vr, vf = sim_mm(raw), sim_mm(here)
    d_raw = TriangleGrid(vf, here.faces).distances(vr)
    d_back = TriangleGrid(vr, raw.faces).distances(surface_samples(vf, here.faces))
    tol = s.print.tolerance_mm * (1 + 1e-6)
    assert d_raw.max() <= tol and d_back.max() <= tol


def test_a_seam_round_of_only_long_faces_changes_nothing():
    """A seam zone whose faces are all longer than SEAM_MAX_EDGE_VOX keeps them as they are:
    no cube, no task, the mesh unchanged (an IndexError on an empty cube list before)."""
    import types

    import qjulia.distributed.bricks as B
    V = np.array([[0, 0, 0], [20, 0, 0], [0, 20, 0], [0, 0, 20]], float) * B.SEAM_MAX_EDGE_VOX
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)
    spec = types.SimpleNamespace(tolerance_mm=0.1, k_mm=1.0, lo=(0, 0, 0), h=1.0, brick=32, bricks_per_axis=2)
    calls = []
    V2, F2, lab, ri = B._seam_round(V, F, np.ones(4, bool), 0.5, spec, V.copy(), F.copy(),
                                    lambda fn, tasks: calls.append(tasks) or iter(()))
    assert np.array_equal(V2, V) and np.array_equal(F2, F) and (lab == -1).all() and not calls
    assert ri["cubes"] == 0 and ri["simplified"] == 0 and ri["faces_after"] == ri["faces_before"]


def test_cells_near_kernel_equals_its_numpy_twin():
    """The seam pass's cube lookup (numba) and its numpy twin: the same hits in the same order
    (by cube, then by the cube's offset from the point's lowest, then by point), for points
    on and off cube boundaries, margins reaching one to three cubes, keys that miss cubes and
    points past the grid (whose keys alias)."""
    import qjulia.distributed.bricks as B
    rng = np.random.default_rng(7)
    nb, brick = 5, 16.0
    x = np.concatenate([rng.uniform(-20, nb * brick + 20, (3000, 3)),
                        np.round(rng.uniform(0, nb * brick, (500, 3)) / 8) * 8])     # on the boundaries
    cells = np.stack(np.meshgrid(*[np.arange(-1, nb + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
    keys = np.unique(B._cube_key(cells[rng.random(cells.shape[0]) < 0.6], nb))
    for offset, margin in ((0.5, 0.0), (0.5, 3.5), (0.25, 17.0), (0.5, 30.0)):
        got = B._cells_near(x, brick, offset, margin, keys, nb)
        want = B._cells_near_np(x, brick, offset, margin, keys, nb)
        assert got[0].size > x.shape[0] // 4 and all(np.array_equal(a, b) for a, b in zip(got, want))
    assert all(a.size == 0 for a in B._cells_near(x, brick, 0.5, 1.0, keys[:0], nb))


class _Reversed:
    """An engine that runs every task of a call, then hands the results back last first (a
    cluster's results arrive in any order)."""
    workers, distributed, describe = 1, False, "reversed"

    def run(self, fn, tasks, *, names=None):
        out = [(i, fn(*a)) for i, a in enumerate(tasks)]
        return iter(out[::-1])


def test_seam_results_merged_as_they_arrive_give_the_mesh_of_cube_order():
    """The seam pass merges each cube as its result comes: results arriving last first give
    the mesh (vertices and faces, bit for bit) of results in cube order."""
    s = example_scene("classic", 96, size_mm=10.0)
    here = mesh_bricked(s, brick=32)
    rev = mesh_bricked(s, engine=_Reversed(), brick=32)
    assert here.stats["bricks"]["seam"]["simplified"]
    assert np.array_equal(here.faces, rev.faces) and np.array_equal(here.vertices, rev.vertices)


class _Dropping(_Reversed):
    """An engine that loses the last result of the seam pass's tasks."""

    def run(self, fn, tasks, *, names=None):
        out = [(i, fn(*a)) for i, a in enumerate(tasks)]
        return iter(out[:-1] if fn.__name__ == "seam_task" and len(out) > 1 else out)


def test_a_lost_seam_result_is_an_error_not_a_hole():
    """A seam result that never comes back stops the job (its cube's raw band would stay in the
    mesh beside simplified neighbours); the lazily made tasks can be walked once only."""
    from qjulia.distributed.bricks import Tasks
    s = example_scene("classic", 96, size_mm=10.0)
    with pytest.raises(RuntimeError, match="seam pass: .* results for .* cube tasks"):
        mesh_bricked(s, engine=_Dropping(), brick=32)
    t = Tasks(2, iter([(1,), (2,)]))
    assert len(t) == 2 and list(t) == [(1,), (2,)]
    with pytest.raises(RuntimeError, match="iterate them once"):
        list(t)
