"""Thickening in bricks (issue 22): a field union per brick with a halo. Each brick's thin
task measures the chords of the vertices it owns on the raw mesh of the brick and a halo
(so every thin-core point that can change its samples is found once), and its thick task
meshes smin(field, balls) on its own cubes. The bricked thickened mesh is closed, stitched
across its seams and, without simplification, the one-process thickened mesh: the same core
points, the same faces, vertices within 1e-3 voxel (the chords differ only by Embree's float32
rounding around another centre), volume and thin-part figures within 1e-4 relative."""
import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import EXAMPLES, example_scene
from qjulia import Scene
from qjulia.cli import main
from qjulia.distributed.meshjob import BrickError, mesh_bricked
from qjulia.meshing import repair
from qjulia.meshing.distance import TriangleGrid, surface_samples
from qjulia.meshing.pipeline import mesh
from qjulia.scene import Julia, MeshSettings

N = 56


@pytest.fixture(scope="module")
def scene():
    """A tube-like set at 25 mm whose thin strands are thinner than 3 mm: ~330 core points,
    18 % more volume once thickened (tests/meshing/test_print.py's sparse-vs-dense scene)."""
    s = Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=8), mesh=MeshSettings(resolution=N))
    return dataclasses.replace(s, print=dataclasses.replace(s.print, size_mm=25.0, min_thickness_mm=3.0))


@pytest.fixture(scope="module")
def one(scene):
    return {True: mesh(scene), False: mesh(scene, simplify=False)}


@pytest.fixture(scope="module")
def bricked16(scene):
    return mesh_bricked(scene, brick=16, simplify=False)


def _closed_and_as_one(br, one):
    st, so = br.stats, one.stats
    chk = repair.check_mesh(br.vertices, br.faces)
    assert chk.ok and st["watertight"] and st["winding_consistent"], chk
    assert st["bodies"] == so["bodies"] == 1 and st["genus"] == so["genus"]
    kb, ko = st["thicken"], so["thicken"]
    assert kb["thickened"] and kb["per_brick"] and kb["core_points"] == ko["core_points"] > 100
    assert kb["volume_added"] == pytest.approx(ko["volume_added"], rel=1e-4) and ko["volume_added"] > 0.1
    assert kb["radius_mm"] == pytest.approx(ko["radius_mm"], rel=1e-4)
    assert (st["bricks"]["seam_vertices"] > 0) == (st["bricks"]["brick_tasks"] > 1)   # the bricks were stitched


def _same_surface(br, one):
    """Without simplification: the same faces, every vertex within 1e-3 voxel of the other mesh."""
    st, so = br.stats, one.stats
    assert st["faces"] == so["faces"]
    va, vb = one.to_scene(one.vertices) / one.voxel, br.to_scene(br.vertices) / br.voxel
    assert max(cKDTree(va).query(vb)[0].max(), cKDTree(vb).query(va)[0].max()) < 1e-3
    assert st["volume"] == pytest.approx(so["volume"], rel=1e-4)
    for k in ("min_mm", "p1_mm", "p5_mm"):
        assert st["thickness"][k] == pytest.approx(so["thickness"][k], rel=1e-4), k
    assert st["thickness"]["below_limit"] == so["thickness"]["below_limit"]


@pytest.mark.parametrize("brick", [16, 32, 64])    # 64: one brick, the whole grid
def test_bricked_thickening_is_the_one_process_thickening(scene, one, bricked16, brick):
    br = bricked16 if brick == 16 else mesh_bricked(scene, brick=brick, simplify=False)
    if brick >= N:     # one brick is the in-process job itself (its thicken stage): the same mesh, bit for bit
        assert br.stats["thicken"] == one[False].stats["thicken"] and br.stats["thicken"]["thickened"]
        assert np.array_equal(br.faces, one[False].faces) and np.array_equal(br.vertices, one[False].vertices)
        assert br.stats["bricks"]["computed"] == {"seed": 0, "brick": 1}
        return
    _closed_and_as_one(br, one[False])
    _same_surface(br, one[False])
    c = br.stats["bricks"]["computed"]
    assert c["survey"] >= c["thin"] > 1
    if brick == 16:    # the balls reach into bricks with no surface of their own: those are meshed too
        assert c["thick"] > c["thin"]


def test_bricked_thickening_simplified_within_the_tolerance(scene, one):
    br = mesh_bricked(scene, brick=16)
    o = one[True]
    _closed_and_as_one(br, o)
    st = br.stats
    tol = scene.print.tolerance_mm
    # both ways against the one-process thickened raw mesh, at the bricked mesh's mm scale
    raw = o.raw_vertices * br.scale + br.offset
    d_raw = TriangleGrid(br.vertices, br.faces).distances(raw)
    d_back = TriangleGrid(raw, o.raw_faces).distances(surface_samples(br.vertices, br.faces))
    assert max(d_raw.max(), d_back.max()) <= tol * 1.01
    assert st["faces"] < 0.8 * st["faces_raw"] and st["faces"] <= 1.15 * o.stats["faces"]
    assert st["volume"] == pytest.approx(o.stats["volume"], rel=2e-3)
    assert st["thickness"]["below_limit"] == 0.0 and st["thickness"]["p1_mm"] >= 0.95 * scene.print.min_thickness_mm


def test_bricked_thickening_on_a_local_cluster_is_the_in_process_one(scene, one, bricked16, dask2):
    br = mesh_bricked(scene, engine=dask2, brick=16, simplify=False)
    assert br.stats["bricks"]["workers"] == 2
    _closed_and_as_one(br, one[False])
    # every task is a pure function of its inputs: the same mesh bit for bit
    assert np.array_equal(br.faces, bricked16.faces) and np.array_equal(br.vertices, bricked16.vertices)


def test_bricked_thickening_through_the_cli_with_a_cache(tmp_path, capfd):
    import trimesh
    argv = ["mesh", str(EXAMPLES / "classic.toml"), "--resolution", "64", "--size-mm", "10",
            "--min-thickness-mm", "0.8", "-q"]
    runs = {}
    for tag, extra in (("one", []), ("bricks", ["--brick", "16", "--cache", f"{tmp_path}/c"]),
                       ("again", ["--brick", "16", "--cache", f"{tmp_path}/c"])):
        out = tmp_path / f"{tag}.stl"
        rc = main([*argv, "-o", str(out), *extra])
        _, err = capfd.readouterr()
        assert rc == 0 and "Traceback" not in err, err
        m = trimesh.load(out, force="mesh")
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0
        runs[tag] = (json.loads((tmp_path / f"{tag}.stl.json").read_text())["stats"], out.read_bytes())
    one, br, again = runs["one"][0], runs["bricks"][0], runs["again"][0]
    assert br["thicken"]["core_points"] == one["thicken"]["core_points"] > 10
    assert br["thicken"]["volume_added"] == pytest.approx(one["thicken"]["volume_added"], rel=1e-4)
    assert br["bodies"] == one["bodies"] and br["genus"] == one["genus"]
    assert br["volume"] == pytest.approx(one["volume"], rel=2e-3)
    assert br["bricks"]["brick_tasks"] > 8
    assert again["bricks"]["computed"] == {"seed": 0, "brick": 0} and runs["again"][1] == runs["bricks"][1]


def test_thickening_with_keep_largest_is_refused_in_bricks(tmp_path, capsys):
    """Which body is the largest (the one-process clean drops the rest before thickening) is
    known only once every brick is in: one line, exit 2."""
    s = example_scene("classic", 64, min_thickness_mm=0.8)
    with pytest.raises(BrickError, match="largest"):
        mesh_bricked(dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, keep="largest")), brick=32)
    toml = tmp_path / "largest.toml"
    toml.write_text((EXAMPLES / "classic.toml").read_text().replace("[mesh]\n", "[mesh]\nkeep = \"largest\"\n", 1))
    rc = main(["mesh", str(toml), "-o", f"{tmp_path}/m.stl", "--resolution", "64", "--brick", "32",
               "--min-thickness-mm", "0.8"])
    err = capsys.readouterr().err
    assert rc == 2 and "largest" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "m.stl").exists()
