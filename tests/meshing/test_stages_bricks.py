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


#: the brick tasks (qjulia.distributed.bricks), where meshjob and the tasks take them from
TASKS = ("brick_task", "thin_task", "thick_task", "probe_task")
#: the stage calls a task makes, by kind: the one-process stages (*) then, per task kind, what
#: follows (a probe's inner brick_task is its own run, marked "brick_task" in the probe's)
MESH = ["sample_field", "march_field", "weld_field", "pieces"]


def _counted_run(scene, monkeypatch, **kw):
    """The bricked job (brick 32, parts kept) with every stage function of BRICK_STAGES and
    every task of TASKS counted: (result, runs: [(task name, [its direct stage calls and
    inner tasks, in order])] in the order the tasks started)."""
    from qjulia.distributed import meshjob
    runs, stack = [], []
    for mod, name in BRICK_STAGES:
        fn = getattr(mod, name)
        assert getattr(bricks_mod, name) is fn     # the stage module's function, not a copy

        def counted(*a, _fn=fn, _name=name, **k):
            stack[-1][1].append(_name)
            return _fn(*a, **k)
        monkeypatch.setattr(mod, name, counted)
        monkeypatch.setattr(bricks_mod, name, counted)
    for name in TASKS:
        fn = getattr(bricks_mod, name)

        def task(*a, _fn=fn, _name=name, **k):
            if stack:
                stack[-1][1].append(_name)
            stack.append((_name, []))
            runs.append(stack[-1])
            try:
                return _fn(*a, **k)
            finally:
                stack.pop()
        monkeypatch.setattr(bricks_mod, name, task)
        if hasattr(meshjob, name):
            monkeypatch.setattr(meshjob, name, task)
    r = pipeline.mesh(scene, bricks=Bricks(brick=32, keep_parts=True), **kw)
    return r, runs


@pytest.mark.parametrize("kind", ["plain", "thick", "target"])
def test_every_brick_task_calls_the_stage_functions_once_in_order(scene, monkeypatch, kind):
    """Each stage function, replaced in its stage module and where the brick tasks took it
    from, is called in the stage order by each task: a brick task sample_field, march_field,
    weld_field, pieces, then simplify_locked for a brick of MIN_SIMPLIFY_FACES raw faces or
    more (plain); with print.min_thickness_mm (thick) the survey's brick tasks sample_field
    only, each thin task march_field, weld_field and each thick task the brick's meshing
    (march_field .. simplify_locked: its field is the thickened one); with a face target (target) each probe task a brick task
    without simplification, then simplify_locked once per tolerance. The mesh is what it is
    without the counters."""
    sc, kw = scene, {}
    if kind == "thick":
        sc = example_scene("classic", N, size_mm=10.0, min_thickness_mm=0.8)
    elif kind == "target":
        kw = {"target_faces": 3000}
    plain = pipeline.mesh(sc, bricks=Bricks(brick=32), **kw)
    r, runs = _counted_run(sc, monkeypatch, **kw)
    assert np.array_equal(r.vertices, plain.vertices) and np.array_equal(r.faces, plain.faces)
    by = {}
    for name, calls in runs:
        by.setdefault(name, []).append(calls)
    parts = r.stats["_parts"]
    order = [name for _, name in BRICK_STAGES]
    if kind == "thick":
        assert by["brick_task"] and all(c == ["sample_field"] for c in by["brick_task"]), by["brick_task"]
        assert by["thin_task"] and all(c == ["march_field", "weld_field"] for c in by["thin_task"]), by["thin_task"]
        assert len(by["thick_task"]) == len(parts) > 1
        runs_mesh = by["thick_task"]
        order = order[1:]      # (its field: thickened_blocks, not a flood)
    else:
        assert "thin_task" not in by and "thick_task" not in by
        runs_mesh = by["brick_task"]
        if kind == "target":
            probes = by["probe_task"]
            assert probes and all(c[0] == "brick_task" and set(c[1:]) <= {"simplify_locked"} for c in probes)
            assert any(len(c) > 1 for c in probes), probes
            runs_mesh = runs_mesh[len(probes):]     # a probe's own brick task runs first: no tolerance
            assert all(c == MESH for c in by["brick_task"][:len(probes)])
        else:
            assert "probe_task" not in by
        assert len(runs_mesh) == r.stats["bricks"]["brick_tasks"] > 1
    for calls in runs_mesh:
        assert calls in (order, order[:-1]), calls
    big = sum(int(p["raw_faces"]) >= MIN_SIMPLIFY_FACES for p in parts)
    assert sum(c.count("simplify_locked") for c in runs_mesh) == big > 0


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


def test_sample_field_refuses_inputs_its_mode_would_ignore(scene):
    """A box without seeds (it would flood the whole grid from the seed lines) and dense with
    seeds or a box (the dense grid has no flood) raise ValueError; seeds with no box flood the
    whole grid from them (outgoing empty, the blocks of the whole grid as the box)."""
    from qjulia.meshing.sampling import seed_subblocks, subblocks_per_axis
    grid, level, P = _job(scene)
    bs = scene.mesh.block
    seeds, _, _ = seed_subblocks(grid, P, level, bs=bs)
    ns = subblocks_per_axis(grid.n, bs)
    whole = (np.zeros(3, np.int64), np.full(3, ns))
    with pytest.raises(ValueError, match="needs the brick's seeds"):
        sample.sample_field(grid, P, level, bs=bs, box=whole)
    with pytest.raises(ValueError, match="dense"):
        sample.sample_field(grid, P, level, bs=bs, dense=True, seeds=seeds)
    with pytest.raises(ValueError, match="dense"):
        sample.sample_field(grid, P, level, bs=bs, dense=True, box=whole)
    free = sample.sample_field(grid, P, level, bs=bs, seeds=seeds)
    boxed = sample.sample_field(grid, P, level, bs=bs, seeds=seeds, box=whole)
    assert free.outgoing is not None and free.outgoing.size == 0
    assert np.array_equal(free.sparse.origins, boxed.sparse.origins)
    assert np.array_equal(free.sparse.values, boxed.sparse.values, equal_nan=True)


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
