"""Every --brick / --workers / --cache combination on tiny grids (issue 22): one brick, bricks
larger than the grid, many bricks, with and without simplification. Each run ends without a
traceback, writes a closed, consistently wound mesh and is the single-process mesh: the same
raw mesh exactly without simplification, within the tolerance both ways of it (and about
as many faces) with it. The Dask runs use a real 2-worker LocalCluster."""
import numpy as np
import pytest

from conftest import EXAMPLES, example_scene
from qjulia.cli import main
from qjulia.distributed.meshjob import mesh_bricked
from qjulia.meshing import repair
from qjulia.meshing.distance import TriangleGrid, surface_samples
from qjulia.meshing.pipeline import mesh
from oracles.solid import canonical_mesh

N = 64
SIZE_MM = 10.0      # the default 0.025 mm tolerance is 0.16 voxel here: the bricks do simplify
BRICKS = [16, 32, 64, 512]   # many bricks (64), 8 bricks, one brick = the grid, one larger than it


@pytest.fixture(scope="module")
def scene():
    return example_scene("classic", N, size_mm=SIZE_MM)


@pytest.fixture(scope="module")
def single(scene):
    return {True: mesh(scene), False: mesh(scene, simplify=False)}


def _same_as_single(br, one, scene, simplify):
    st = br.stats
    chk = repair.check_mesh(br.vertices, br.faces)
    assert chk.ok and st["watertight"] and st["winding_consistent"], chk
    assert st["genus"] == one.stats["genus"] and st["bodies"] == one.stats["bodies"]
    if not simplify:
        ka, fa, _ = canonical_mesh(one, scene, N)
        kb, fb, _ = canonical_mesh(br, scene, N)
        assert np.array_equal(ka, kb) and np.array_equal(fa, fb)
        return
    tol = scene.print.tolerance_mm
    # both ways against the single-process raw mesh, at the bricked mesh's mm scale
    raw = one.raw_vertices * br.scale + br.offset
    d_raw = TriangleGrid(br.vertices, br.faces).distances(raw)
    d_back = TriangleGrid(raw, one.raw_faces).distances(surface_samples(br.vertices, br.faces))
    assert max(d_raw.max(), d_back.max()) <= tol * 1.001
    assert st["faces"] < 0.8 * st["faces_raw"]                    # it did simplify
    assert st["faces"] <= 1.15 * one.stats["faces"]


@pytest.mark.parametrize("simplify", [True, False])
@pytest.mark.parametrize("brick", BRICKS)
def test_in_process_bricks_with_and_without_cache(scene, single, tmp_path, brick, simplify):
    br = mesh_bricked(scene, brick=brick, simplify=simplify, cache=tmp_path / "c")
    b = br.stats["bricks"]
    assert b["brick"] == min(brick, N) and (b["brick_tasks"] == 1) == (brick >= N)
    _same_as_single(br, single[simplify], scene, simplify)
    again = mesh_bricked(scene, brick=brick, simplify=simplify, cache=tmp_path / "c")   # all from the cache
    assert again.stats["bricks"]["computed"] == {"seed": 0, "brick": 0}
    assert np.array_equal(again.faces, br.faces) and np.array_equal(again.vertices, br.vertices)


@pytest.mark.parametrize("simplify", [True, False])
@pytest.mark.parametrize("brick", [16, 48])
def test_dask_bricks(scene, single, dask2, brick, simplify):
    """Bricks under the grid run on the workers (the processes that ran brick tasks, by their
    pids in peak_rss_mb, are workers): the single-process mesh."""
    br = mesh_bricked(scene, engine=dask2, brick=brick, simplify=simplify)
    b = br.stats["bricks"]
    assert b["workers"] == 2 and b["bricks_per_axis"] > 1 and not b.get("one_brick")
    pids = {str(p) for p in dask2.client.run(__import__("os").getpid).values()}
    ran = set(b["peak_rss_mb"]) - {"driver"}
    assert ran and ran <= pids, (ran, pids)
    _same_as_single(br, single[simplify], scene, simplify)
    # the workers never load pymeshlab (its shutdown printed malloc_consolidate errors)
    assert not any(dask2.client.run(lambda: __import__("sys").modules.get("pymeshlab") is not None).values())


def test_one_brick_on_a_dask_engine_runs_here_and_says_so(scene, single, dask2):
    """One brick on a cluster the caller started runs in this process (the one-process job),
    and the report says so: no worker ran a task."""
    br = mesh_bricked(scene, engine=dask2, brick=512, simplify=False)
    b = br.stats["bricks"]
    assert b["one_brick"] and b["workers"] == 0 and b["brick_tasks"] == 1
    assert b["engine"] == f"in process (one brick), not on {dask2.describe}"
    assert set(b["peak_rss_mb"]) == {"driver"}
    _same_as_single(br, single[False], scene, False)


@pytest.mark.parametrize("argv", [
    ["--workers", "2"],                                   # the default brick: one brick
    ["--brick", "16", "--no-simplify"],
    ["--cache", "{d}/c", "--brick", "2048"],              # larger than the grid
    ["--brick", "24"],                                    # not a whole number of blocks
])
def test_cli_combinations_write_a_closed_mesh_without_a_traceback(tmp_path, capfd, argv):
    import trimesh
    argv = [a.format(d=tmp_path) for a in argv]
    out = tmp_path / "m.stl"
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", str(N),
               "--size-mm", str(SIZE_MM), "-q", *argv])
    _, err = capfd.readouterr()
    assert rc == 0 and "Traceback" not in err and "malloc" not in err, err
    m = trimesh.load(out, force="mesh")
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
