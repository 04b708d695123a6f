"""A bricked job's brick tasks run the stage functions of qjulia.meshing.stages (issue 22):
sample_field, march_field, weld_field, pieces and simplify_locked, the very functions (not
copies) that the in-process stages sample, extract and weld call with the job's inputs, each
once per brick task, in that order; and those functions with a brick's explicit inputs give what
the in-process job gives (the flood from every seed over the whole grid is the in-process flood,
a brick's pieces are the components one process cleans, the locked vertices stay bit for bit)."""
import sys

import numpy as np
import pytest

from conftest import example_scene
from qjulia.distributed import bricks as bricks_mod
from qjulia.distributed.meshjob import Bricks
from qjulia.meshing import pipeline, repair
from qjulia.meshing.plan import mesh_grid, mesh_setup
from qjulia.meshing.stages import clean, extract, sample, simplify, weld
from qjulia.meshing.stages.simplify import MIN_SIMPLIFY_FACES

N = 64
#: the stage functions a brick task calls, in order (simplify_locked: bricks of enough faces)
BRICK_STAGES = [(sample, "sample_field"), (extract, "march_field"), (weld, "weld_field"), (clean, "pieces"),
                (simplify, "simplify_locked")]


@pytest.fixture(scope="module")
def scene():
    return example_scene("classic", N, size_mm=10.0)


def test_every_brick_task_calls_the_stage_functions_once_in_order(scene, monkeypatch):
    """Each stage function, replaced in its stage module and where the brick tasks took it
    from, is called once per brick task (simplify_locked once per brick of MIN_SIMPLIFY_FACES
    raw faces or more), in the stage order, and the mesh is what it is without the counters."""
    plain = pipeline.mesh(scene, bricks=Bricks(brick=32))
    calls = []
    for mod, name in BRICK_STAGES:
        fn = getattr(mod, name)
        assert getattr(bricks_mod, name) is fn     # the stage module's function, not a copy

        def counted(*a, _fn=fn, _name=name, **k):
            calls.append(_name)
            return _fn(*a, **k)
        monkeypatch.setattr(mod, name, counted)
        monkeypatch.setattr(bricks_mod, name, counted)
    r = pipeline.mesh(scene, bricks=Bricks(brick=32, keep_parts=True))
    parts = r.stats["_parts"]
    tasks = r.stats["bricks"]["brick_tasks"]
    assert tasks > 1 and calls
    # one run of the stages per brick task, in order
    runs, cur = [], None
    for c in calls:
        if c == "sample_field":
            cur = []
            runs.append(cur)
        cur.append(c)
    assert len(runs) == tasks
    order = [name for _, name in BRICK_STAGES]
    for run in runs:
        assert run in (order, order[:4]), run
    big = sum(int(p["raw_faces"]) >= MIN_SIMPLIFY_FACES for p in parts)
    assert calls.count("simplify_locked") == big > 0
    assert np.array_equal(r.vertices, plain.vertices) and np.array_equal(r.faces, plain.faces)


def test_the_in_process_stages_call_the_same_stage_functions(scene):
    """sample, extract and weld of the in-process job call sample_field, march_field and
    weld_field (the code the brick tasks run), clean calls to_scene and on_cap (what a brick's
    pieces call), once each."""
    shared = {getattr(m, n).__code__: n for m, n in ((sample, "sample_field"), (extract, "march_field"),
                                                    (weld, "weld_field"), (clean, "to_scene"), (clean, "on_cap"))}
    seen = []

    def prof(frame, event, arg):
        if event == "call" and frame.f_code in shared:
            seen.append((shared[frame.f_code], frame.f_back.f_code.co_name))
    sys.setprofile(prof)
    try:
        pipeline.mesh(scene)
    finally:
        sys.setprofile(None)
    assert seen == [("sample_field", "sample"), ("march_field", "extract"), ("weld_field", "weld"),
                    ("on_cap", "clean"), ("to_scene", "clean")], seen


def _job(scene):
    grid = mesh_grid(scene, N)
    level, _, _, _, P, dust = mesh_setup(scene, grid)
    return grid, level, P


def test_a_flood_from_every_seed_over_the_whole_grid_is_the_in_process_flood(scene):
    """sample_field with a brick's inputs (seeds, box) as the whole grid: the same blocks, values
    bit for bit and active sub-blocks as the in-process sparse flood; nothing leaves the box."""
    from qjulia.meshing.sampling import seed_subblocks, subblocks_per_axis
    grid, level, P = _job(scene)
    bs = scene.mesh.block
    whole = sample.sample_field(grid, P, level, bs=bs)
    seeds, _, _ = seed_subblocks(grid, P, level, bs=bs)
    ns = subblocks_per_axis(grid.n, bs)
    brick = sample.sample_field(grid, P, level, bs=bs, seeds=seeds, box=(np.zeros(3, np.int64), np.full(3, ns)))
    assert brick.outgoing.size == 0 and whole.outgoing is None
    a, b = whole.sparse, brick.sparse
    oa, ob = np.lexsort(a.origins.T), np.lexsort(b.origins.T)
    assert np.array_equal(a.origins[oa], b.origins[ob])
    assert np.array_equal(a.values[oa], b.values[ob], equal_nan=True)
    assert np.array_equal(a.active[oa], b.active[ob])


def test_a_bricks_pieces_are_the_components_one_process_cleans(scene):
    """pieces() on the whole grid's raw mesh: the faces, degenerate count, components (sizes),
    bodies and volume of repair.clean keeping every component; noncap counts the vertices off
    the cap layer."""
    grid, level, P = _job(scene)
    raw = weld.weld_field(extract.march_field(sample.sample_field(grid, P, level, bs=scene.mesh.block)), grid.n)
    off = int((~clean.on_cap(raw.vertices, grid.n)).sum())
    v_scene = raw.vertices * grid.h + grid.lo
    f = raw.faces.copy()
    pc = clean.pieces(raw, grid)
    assert raw.vertices is None and np.array_equal(pc.vertices, v_scene[pc.source])
    c = repair.clean(v_scene, f, keep="all", min_faces=0, voids=True)
    assert pc.noncap == off > 0
    assert pc.faces.shape[0] == c.faces.shape[0] and pc.degenerate == c.degenerate_removed
    assert sorted(pc.piece_faces.tolist(), reverse=True) == c.sizes
    assert int((pc.piece_vol6 > 0).sum()) == c.bodies and int((pc.piece_vol6 < 0).sum()) == c.voids
    assert pc.piece_vol6.sum() / 6.0 == pytest.approx(c.volume, rel=1e-12)
    assert np.array_equal(np.bincount(pc.piece), pc.piece_faces)


def test_simplify_locked_keeps_the_locked_vertices_bit_for_bit(scene):
    """simplify_locked on a piece with a locked slab: fewer faces, every locked vertex kept at
    its raw position exactly, within the tolerance both ways (mm at k_mm), the open rim kept."""
    grid, level, P = _job(scene)
    raw = weld.weld_field(extract.march_field(sample.sample_field(grid, P, level, bs=scene.mesh.block)), grid.n)
    pc = clean.pieces(raw, grid)
    v, f = pc.vertices, pc.faces
    k_mm = 10.0 / float(np.ptp(v, axis=0).max())
    lock = v[:, 0] < np.quantile(v[:, 0], 0.3)
    tol = 0.5 * grid.h * k_mm
    vs, fs, src, info = simplify.simplify_locked(v, f, tol, k_mm=k_mm, locked=lock)
    assert info["simplified"] and fs.shape[0] < f.shape[0]
    kept = lock[src]
    assert kept.sum() == lock.sum()
    assert np.array_equal(vs[kept], v[src[kept]])          # bit for bit, not within rounding
    assert max(info["hausdorff"]) <= tol
    d = repair.point_distances(v[~lock][::7] * k_mm, vs * k_mm, fs)
    assert float(d.max()) <= tol * 1.0001
    v2, f2, src2, info2 = simplify.simplify_locked(v, f, tol, k_mm=k_mm, locked=np.ones(v.shape[0], bool))
    assert not info2["simplified"] and v2 is v and f2 is f
