"""Bricked, out-of-core meshing (qjulia.distributed.meshjob) on a real 2-worker Dask cluster:
the raw bricked mesh is the single-process mesh exactly; simplified per brick it is watertight,
manifold3d-clean after a file round trip, within the tolerance of the raw mesh and validates
against the tracer; a cache resumes an interrupted job computing only the missing bricks; a
worker killed mid-job changes nothing."""
import os
import signal

import numpy as np
import pytest

from conftest import EXAMPLES, example_scene
from qjulia.cli import main
from qjulia.distributed.bricks import BrickSpec, seed_task
from qjulia.distributed.engine import InProcess, open_engine
from qjulia.distributed.meshjob import choose_brick, mesh_bricked
from qjulia.meshing import repair
from qjulia.meshing.repair import manifold_gate
from oracles.solid import canonical_mesh, edge_defects
from qjulia.meshing.pipeline import mesh, mesh_grid

N = 256


canonical = canonical_mesh


@pytest.fixture(scope="module")
def raw256():
    s = example_scene("classic", N)
    return s, mesh(s, simplify=False)


def test_raw_bricked_mesh_on_two_workers_equals_the_single_process_mesh(raw256, dask2):
    s, one = raw256
    br = mesh_bricked(s, engine=dask2, brick=64, simplify=False)
    b = br.stats["bricks"]
    assert b["workers"] == 2 and b["brick"] == 64 and b["bricks_per_axis"] == 4
    assert b["computed"]["brick"] == b["brick_tasks"] > 8
    assert len([k for k in b["peak_rss_mb"] if k != "driver"]) == 2     # both workers ran bricks
    ka, fa, va = canonical(one, s, N)
    kb, fb, vb = canonical(br, s, N)
    assert np.array_equal(ka, kb) and np.array_equal(fa, fb)
    assert np.abs(va - vb).max() < 1e-3 * one.voxel * one.scale          # float32 atlas rounding only
    assert br.stats["faces"] == one.stats["faces"]
    assert manifold_gate(br.vertices.astype(np.float32), br.faces)["manifold_status"] == "NoError"
    assert br.stats["genus"] == one.stats["genus"]
    assert br.stats["volume"] == pytest.approx(one.stats["volume"], rel=1e-6)   # summation order


def test_simplified_bricks_are_watertight_within_tolerance_and_validate(tmp_path, dask2):
    import trimesh
    # at 20 mm the default 0.025 mm tolerance is 0.3 voxel: the bricks do simplify
    s = example_scene("classic", N, size_mm=20.0)
    br = mesh_bricked(s, engine=dask2, brick=64)
    st = br.stats
    assert st["simplified"] and st["faces"] < 0.7 * st["faces_raw"]
    tol = s.print.tolerance_mm
    assert max(st["hausdorff_mm"]) <= tol
    out = tmp_path / "b.stl"
    br.save(out)
    m = trimesh.load(out, force="mesh")          # vertices merged by position, as a slicer reads it
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0 and len(m.faces) == st["faces"]
    assert edge_defects(np.asarray(m.faces)) == {"boundary": 0, "repeated": 0, "self_loops": 0}
    assert manifold_gate(np.asarray(m.vertices), np.asarray(m.faces))["manifold_status"] == "NoError"
    v, f = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int32)
    # the Hausdorff distance to the raw mesh (at the same mm scale), measured here both ways
    raw = mesh(s, simplify=False)
    k = br.scale / raw.scale
    d_raw, _, d_pts = repair.distances(raw.vertices * k + (br.offset - raw.offset * k), raw.faces, v, f)
    assert d_raw.max() <= tol + 1e-4 and d_pts.max() <= tol + 1e-4
    # and it still looks like the set (IoU >= 0.99 in every view)
    from qjulia.march.framing import frame_scene
    from qjulia.validate.report import validate_mesh
    framed, _ = frame_scene(s, 192, 192, iterations=st["iterations"])
    rep, _ = validate_mesh(framed, br.to_scene(br.vertices), br.faces, level=br.level, voxel=br.voxel,
                           iterations=st["iterations"], views=6, size=(192, 192))
    assert rep.summary["min_iou"] >= 0.99, rep.summary


class Interrupted(InProcess):
    """In-process, interrupted (KeyboardInterrupt) after `after` task results."""

    def __init__(self, after: int):
        self.after, self.seen = after, 0

    def run(self, fn, tasks, *, names=None):
        for i, r in super().run(fn, tasks, names=names):
            if self.seen == self.after:
                raise KeyboardInterrupt
            self.seen += 1
            yield i, r


def test_interrupted_cached_job_reruns_only_the_missing_bricks(tmp_path):
    s = example_scene("classic", 128)
    with pytest.raises(KeyboardInterrupt):
        mesh_bricked(s, engine=Interrupted(after=6), brick=32, cache=tmp_path / "c")   # 1 seed task + 5 bricks
    again = mesh_bricked(s, brick=32, cache=tmp_path / "c")
    b = again.stats["bricks"]
    assert b["computed"] == {"seed": 0, "brick": b["brick_tasks"] - 5} and b["cached"] == 6
    third = mesh_bricked(s, brick=32, cache=tmp_path / "c")
    assert third.stats["bricks"]["computed"] == {"seed": 0, "brick": 0}
    fresh = mesh_bricked(s, brick=32)
    for r in (again, third):
        r.save(tmp_path / "r.stl")
        fresh.save(tmp_path / "f.stl")
        assert (tmp_path / "r.stl").read_bytes() == (tmp_path / "f.stl").read_bytes()
    # a different setting is a different job: nothing of the first is reused
    other = mesh_bricked(s, brick=32, cache=tmp_path / "c", simplify=False)
    assert other.stats["bricks"]["cached"] == 0


class KillOneWorker:
    """A DaskEngine that kills one worker process (SIGKILL) when the first brick result arrives."""

    def __init__(self, engine):
        self.engine, self.killed = engine, None
        self.workers, self.dashboard, self.distributed = engine.workers, engine.dashboard, True
        self.describe = engine.describe

    def run(self, fn, tasks, *, names=None):
        for i, r in self.engine.run(fn, tasks, names=names):
            if self.killed is None and fn.__name__ == "brick_task":
                pids = self.engine.client.run(os.getpid)
                self.killed = sorted(pids.values())[0]
                os.kill(self.killed, signal.SIGKILL)
            yield i, r


def test_a_worker_killed_mid_job_gives_the_identical_mesh():
    s = example_scene("classic", 192)
    ref = mesh_bricked(s, brick=32, simplify=False)
    with open_engine(workers=2) as engine:
        k = KillOneWorker(engine)
        got = mesh_bricked(s, engine=k, brick=32, simplify=False)
    assert k.killed is not None
    assert got.stats["bricks"]["brick_tasks"] > 20
    assert np.array_equal(got.faces, ref.faces) and np.array_equal(got.vertices, ref.vertices)


def test_seed_parts_together_are_the_whole_line_set():
    s = example_scene("classic", 96)
    from qjulia.fractal.params import pack_julia
    from qjulia.meshing.pipeline import mesh_level
    g = mesh_grid(s, 96)
    P = tuple(float(x) for x in pack_julia(s.julia, 12))
    lvl = mesh_level(s, g)
    one = BrickSpec(tuple(g.lo), g.h, 96, P, lvl, 8, 32)
    three = BrickSpec(tuple(g.lo), g.h, 96, P, lvl, 8, 32, line_parts=3)
    whole = seed_task(one, 0)["keys"]
    parts = [seed_task(three, k)["keys"] for k in range(3)]
    assert all(p.size for p in parts)
    assert np.array_equal(np.unique(np.concatenate(parts)), whole)


def test_choose_brick_fits_the_budget_and_the_grid():
    assert choose_brick(256, 8, 100.0) == 256                  # never more than the grid
    sizes = [choose_brick(4096, 8, gb) for gb in (0.5, 1.0, 2.0, 4.0)]
    assert sizes == sorted(sizes) and sizes[0] < sizes[-1]
    assert choose_brick(4096, 8, 1e-6) == 8


def test_the_estimate_adds_up():
    from qjulia.distributed import meshjob as M
    seeds = [3000, 4000, 2500, 3500]
    work = 4 * M.SECONDS_PER_BRICK + M.SECONDS_PER_SEED * sum(seeds)
    big = M.SECONDS_PER_BRICK + M.SECONDS_PER_SEED * 4000
    assert M.estimate(seeds, 1)["seconds"] == pytest.approx(work * (1 + M.DRIVER_SHARE))
    assert M.estimate(seeds, 2)["seconds"] == pytest.approx(work / 2 + M.DRIVER_SHARE * work)
    # more workers than bricks can use: the largest brick bounds the wall
    assert M.estimate(seeds, 8)["seconds"] == pytest.approx(big + M.DRIVER_SHARE * work)
    e = M.estimate(seeds, 2)
    assert e["bricks"] == 4 and e["brick_seconds"] == pytest.approx(big)
    assert e["worker_gb"] == pytest.approx(M.worker_gb(4000))
    # choose_brick sizes bricks by the estimate of the fullest brick of that edge
    for b in (64, 256, 512):
        seeds = M.SEEDS_AT_256 * (b / 256) ** M.SEEDS_EXPONENT
        assert M.brick_memory_gb(b) == pytest.approx(M.estimate([seeds], 1)["worker_gb"])
    for gb in (0.3, 0.7, 1.0, 2.0):
        b = choose_brick(4096, 8, gb)
        assert M.brick_memory_gb(b) <= gb
        bigger = [x for x in M.BRICK_SIZES if x > b]
        assert not bigger or M.brick_memory_gb(min(bigger)) > gb
    # the measured bricks behind the table (classic 2048) come back, and it goes on past them
    for seeds, mb in M.WORKER_MB_AT_SEEDS:
        assert M.worker_gb(seeds) == pytest.approx(mb / 1e3)
    (s0, m0), (s1, m1) = M.WORKER_MB_AT_SEEDS[-2:]
    assert M.worker_gb(2 * s1 - s0) == pytest.approx((2 * m1 - m0) / 1e3)
    assert M.worker_gb((s0 + s1) / 2) == pytest.approx((m0 + m1) / 2e3)
    assert M.SEEDS_AT_256 * 2 ** M.SEEDS_EXPONENT == pytest.approx(89_309, rel=0.02)   # the 512 bricks at 2048


def test_a_face_target_in_bricks_is_met_through_a_tolerance_found_on_sample_bricks(tmp_path, capsys):
    """The tolerance comes from sample bricks simplified at two probe tolerances; the job's
    faces are near the target (measured on classic 128-256 in bricks of 32-64: 0.95-1.12x) and
    follow it."""
    import json
    import trimesh
    faces = {}
    for target in (15000, 45000):
        out = tmp_path / f"t{target}.stl"
        rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "128", "--brick", "64",
                   "--target-faces", str(target), "-q"])
        assert rc == 0, capsys.readouterr().err
        st = json.loads((tmp_path / f"t{target}.stl.json").read_text())["stats"]
        ft = st["bricks"]["face_target"]
        assert ft["target"] == target and ft["sample_bricks"] >= 2 and ft["exponent"] < 0
        assert st["simplify"]["target_faces"] == target and st["tolerance_mm"] == ft["tolerance_mm"]
        p0, p1 = ft["probe_mm"]
        assert ft["probe_faces"][0] > ft["probe_faces"][1]       # more faces at the finer probe
        assert 0.7 * target <= st["faces"] <= 1.3 * target, (st["faces"], ft)
        assert max(st["hausdorff_mm"]) <= ft["tolerance_mm"]
        assert trimesh.load(out, force="mesh").is_watertight
        faces[target] = st["faces"]
    assert faces[45000] > 2 * faces[15000]


def test_a_face_target_on_a_cluster_probes_each_sample_brick(dask2):
    """The face target's probe bricks on a 2-worker cluster: the same probes, faces and
    tolerance as in one process (each probe task its own Dask key: with one key for all, Dask
    ran the first sample brick alone and handed its result to every probe)."""
    s = example_scene("classic", 128)
    here = mesh_bricked(s, brick=32, target_faces=20000)
    there = mesh_bricked(s, engine=dask2, brick=32, target_faces=20000)
    a, b = here.stats["bricks"]["face_target"], there.stats["bricks"]["face_target"]
    assert a["sample_bricks"] == 3 and a == b
    assert np.array_equal(here.faces, there.faces)


def test_a_bricked_job_hollows_as_one_process_does(tmp_path, capsys):
    """Hollowing is a later stage: the bricked job runs the same hollow on its stitched mesh."""
    import json
    import trimesh
    argv = ["mesh", str(EXAMPLES / "dendrite.toml"), "--resolution", "48", "--size-mm", "30", "--flat-base",
            "--hollow", "2.5", "-q"]
    got = {}
    for tag, extra in (("one", []), ("bricks", ["--brick", "24"])):
        out = tmp_path / f"{tag}.stl"
        rc = main([*argv, "-o", str(out), *extra])
        assert rc == 0, capsys.readouterr().err
        got[tag] = json.loads((tmp_path / f"{tag}.stl.json").read_text())["stats"]
        m = trimesh.load(out, force="mesh")
        assert m.is_watertight and m.is_winding_consistent
    one, br = got["one"], got["bricks"]
    assert br["bricks"]["brick"] == 24 and br["bricks"]["brick_tasks"] > 1
    for k in ("cavities", "holes"):
        assert br["hollow"][k] == one["hollow"][k] >= 1
    assert br["hollow"]["min_wall_mm"] >= 2.5
    assert br["hollow"]["resin_saved"] == pytest.approx(one["hollow"]["resin_saved"], rel=0.05)


@pytest.mark.parametrize("argv,msg", [
    (["--brick", "32", "--dense"], "--dense samples the whole grid"),
    (["--brick", "4"], "--brick: must be >= 8"),
    (["--workers", "2", "--scheduler", "tcp://x:1"], "not allowed with argument"),
])
def test_bad_brick_flags_exit_2_with_one_line(tmp_path, capsys, argv, msg):
    argv = [a.format(d=tmp_path) for a in argv]
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", f"{tmp_path}/m.stl", "--resolution", "64", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "m.stl").exists()


def test_over_the_budget_the_cli_meshes_in_bricks_and_says_so(tmp_path, capsys):
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", f"{tmp_path}/m.stl", "--resolution", "64",
               "--max-memory-gb", "0.01"])
    out, err = capsys.readouterr()
    assert rc == 0 and "meshing in bricks" in err and "bricks: 8 cells" in out


def test_a_budget_forced_job_is_never_the_one_process_job_it_refused(tmp_path, capsys):
    """Over --max-memory-gb the CLI bricks the job; the whole grid's brick would fit the brick
    model (choose_brick) at 128 with 0.3 GB, and one brick is the one-process job: the brick
    is capped under the grid (brick_below), several bricks run."""
    import json

    from qjulia.distributed.meshjob import brick_below, choose_brick
    assert choose_brick(128, 8, 0.3) == 128 and brick_below(128, 8) == 96
    assert brick_below(97, 8) == 96 and brick_below(8, 8) is None and brick_below(520, 8) == 512
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", f"{tmp_path}/m.stl", "--resolution", "128",
               "--max-memory-gb", "0.3"])
    out, err = capsys.readouterr()
    assert rc == 0 and "meshing in bricks" in err, err
    b = json.loads((tmp_path / "m.stl.json").read_text())["stats"]["bricks"]
    assert b["brick"] == 96 and b["bricks_per_axis"] == 2 and not b.get("one_brick")
    assert "bricks: 96 cells (2^3 grid)" in out


def test_one_brick_with_workers_starts_no_cluster_and_says_so(tmp_path, capsys, monkeypatch):
    """--workers / --scheduler with a plan of one brick: the job runs in this process (the
    one-process job), no cluster is started or connected to, and the line and the sidecar
    say so; a brick under the grid still opens the engine asked for."""
    import json

    from qjulia.distributed import engine as eng
    asked = []
    real = eng.open_engine

    def spy(workers=None, scheduler=None, **kw):
        asked.append((workers, scheduler))
        return real(None, None)           # (no cluster in this test)
    monkeypatch.setattr(eng, "open_engine", spy)
    for extra in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:9"]):
        rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", f"{tmp_path}/m.stl", "--resolution", "97", *extra])
        out, err = capsys.readouterr()
        assert rc == 0, err
        assert asked[-1] == (None, None) and "is one brick: meshing in this process" in err
        b = json.loads((tmp_path / "m.stl.json").read_text())["stats"]["bricks"]
        assert b["one_brick"] and b["workers"] == 0 and b["engine"] == "in process (one brick)"
        assert "bricks: one brick of 104 cells (the whole grid), run in process (one brick)" in out
        assert "Dask" not in out and "--certify-error for a proved bound" in out    # one brick allows it
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", f"{tmp_path}/m.stl", "--resolution", "97",
               "--workers", "2", "--brick", "64", "-q"])
    assert rc == 0 and asked[-1] == (2, None), capsys.readouterr().err


def test_bricked_colors_and_flat_base_through_the_cli(tmp_path, capsys):
    import trimesh
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", f"{tmp_path}/m.ply", "--resolution", "64", "--brick",
               "32", "--colors", "--flat-base", "-q"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    st = __import__("json").loads((tmp_path / "m.ply.json").read_text())["stats"]
    assert st["cut_plane"] is not None and st["bricks"]["brick"] == 32 and "(flat base)" in out
    m = trimesh.load(tmp_path / "m.ply", force="mesh")
    assert m.is_watertight and abs(float(m.bounds[0][2])) < 1e-4
    c = np.asarray(m.visual.vertex_colors)
    assert len(c) == len(m.vertices) and len(np.unique(c[:, :3], axis=0)) > 10


def test_open_edges_are_the_directed_edges_without_a_reverse():
    from qjulia.distributed.bricks import _open_edges
    one = np.array([[0, 1, 2]])
    assert _open_edges(one, 4).tolist() == sorted([0 * 4 + 1, 1 * 4 + 2, 2 * 4 + 0])
    two = np.array([[0, 1, 2], [2, 1, 3]])           # sharing the edge 1-2 (both directions)
    assert _open_edges(two, 4).tolist() == sorted([0 * 4 + 1, 2 * 4 + 0, 1 * 4 + 3, 3 * 4 + 2])
    tet = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    assert _open_edges(tet, 4).size == 0


def test_brick_pieces_label_the_simplified_faces_by_their_own_components():
    """stitch selects components by each face's brick piece (face_piece), so the labels must be
    the connected components of the brick's returned mesh, simplified or not: labelling by the
    first corners of the raw faces only left some faces of small pieces in piece 0 (issue 12:
    classic at 1024 in bricks of 512 dropped a piece partly and stitched 3 open edges)."""
    s = example_scene("classic", 128, size_mm=10.0)
    br = mesh_bricked(s, brick=32, keep_parts=True)
    checked = 0
    for p in br.stats["_parts"]:
        if p["faces"].shape[0] == 0:
            continue
        lab = repair.face_components(p["vertices"], p["faces"])
        pairs = np.unique(np.stack([lab, p["face_piece"]], axis=1), axis=0)
        ncomp = np.unique(lab).size
        assert len(pairs) == ncomp == np.unique(p["face_piece"]).size       # one label per component
        assert p["face_piece"].min() >= 0 and p["face_piece"].max() < p["piece_faces"].size
        if not p["simplified"]:
            assert np.array_equal(np.bincount(p["face_piece"], minlength=p["piece_faces"].size), p["piece_faces"])
        checked += bool(p["simplified"]) and ncomp > 1
    assert checked >= 4                        # simplified bricks with several pieces were tested


@pytest.mark.parametrize("n", [48, 63])
def test_two_bricks_and_one_brick_are_the_single_process_raw_mesh(tmp_path, capsys, n):
    """Two bricks per side (the seam between them stitched), raw, are the single-process mesh
    exactly, also at an odd size (a last brick of a few cells); one brick (the grid no larger
    than the brick: a large --brick) through the CLI writes the single-process file byte for
    byte."""
    s = example_scene("classic", n)
    one = mesh(s, simplify=False)
    br = mesh_bricked(s, brick=32, simplify=False)
    assert br.stats["bricks"]["bricks_per_axis"] == 2 and br.stats["bricks"]["brick_tasks"] > 1
    ka, fa, _ = canonical(one, s, n)
    kb, fb, _ = canonical(br, s, n)
    assert np.array_equal(ka, kb) and np.array_equal(fa, fb)
    common = ["mesh", str(EXAMPLES / "classic.toml"), "--resolution", str(n), "--quiet"]
    assert main([*common, "-o", str(tmp_path / "one.stl"), "--brick", "512"]) == 0, capsys.readouterr().err
    assert main([*common, "-o", str(tmp_path / "ref.stl")]) == 0, capsys.readouterr().err
    assert (tmp_path / "one.stl").read_bytes() == (tmp_path / "ref.stl").read_bytes()


@pytest.mark.parametrize("keep_voids", [False, True])
def test_bricked_small_voids_follow_keep_voids_like_the_single_process_job(keep_voids):
    """Issue 24 item 9 in the bricked job: the 8 small cavities of dust at 96 (under the
    default mesh.min_component_faces) are kept with keep_voids and filled (and counted)
    without, as in the single-process job."""
    s = example_scene("dust", 96, keep_voids=keep_voids)
    one = mesh(s, simplify=False)
    br = mesh_bricked(s, brick=48, simplify=False)
    for st in (one.stats, br.stats):
        assert (st["voids"], st["voids_dropped"]) == ((8, 0) if keep_voids else (0, 8))
    assert br.stats["faces"] == one.stats["faces"] and br.stats["volume"] == pytest.approx(one.stats["volume"], rel=1e-5)
