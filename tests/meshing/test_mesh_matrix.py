"""The mesh invariants over a matrix of non-default settings: the slice at w = 0.35 and on a
rotated basis, print sizes of 20, 80 and 200 mm, the dense (n < 48) and the sparse sampler,
upper-case file extensions, bricks with and without simplification. Grids of 32 to 64.

* sizes in mm: the longest side is the print size, centred on the bed, and the surface is
  the slice of the c = 0 ball (radius sqrt(r^2 - w0^2), 0.5 r ln r = level) to a fraction of
  a voxel, at every size;
* mesh vs march: the written mesh validates against the tracer (IoU, depth);
* formats read back: .STL, .3MF, .GLB (and .PLY, .OBJ) written under their upper-case names,
  read back to the same triangles in mm, the sidecar matching;
* bricks = one process: raw bricks are the single-process mesh; simplified bricks are
  closed and within the bound of it, both ways; --no-simplify reaches the bricked job.

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import dataclasses
import json
import math

import numpy as np
import pytest

from conftest import EXAMPLES
from qjulia import Scene
from qjulia.meshing import repair
from qjulia.meshing.pipeline import mesh, read_sidecar
from oracles.quaternion import ball_level_radius as level_radius
from oracles.solid import canonical_mesh

BASIS = ((0.8, 0.0, 0.0, 0.6), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))
SLICES = {"w0": (0.0, None), "w0.35": (0.35, None), "rotated w0.35": (0.35, BASIS)}




def ball(n, slice_key="w0", size_mm=80.0, c=(0.0, 0.0, 0.0, 0.0), **mesh_kw):
    w0, basis = SLICES[slice_key]
    s = Scene.from_toml(EXAMPLES / "ball.toml")
    return dataclasses.replace(
        s, julia=dataclasses.replace(s.julia, c=c, slice=w0, basis=basis, iterations=30, bailout=1e3),
        mesh=dataclasses.replace(s.mesh, resolution=n, **mesh_kw),
        print=dataclasses.replace(s.print, size_mm=size_mm))


@pytest.mark.parametrize("n", [32, 48])
@pytest.mark.parametrize("size_mm, slice_key", [(20.0, "w0.35"), (80.0, "rotated w0.35"), (200.0, "rotated w0.35"),
                                                (200.0, "w0")])
def test_print_size_placement_and_the_ball_surface(size_mm, slice_key, n):
    """Longest side = size_mm, x and y centred, bottom on the bed, scale and offset as the
    sidecar states them; mapped back to scene units every vertex lies within 0.3 voxel of the
    sphere of the slice's radius; the volume is the ball's within 4 %. Catches: a size other
    than 80 mm scaled as 80, the scale or offset reported for another size, the slice offset
    or the basis lost in the mesher."""
    s = ball(n, slice_key, size_mm)
    res = mesh(s, simplify=False)
    st = res.stats
    v = res.vertices
    lo, hi = v.min(axis=0), v.max(axis=0)
    assert (hi - lo).max() == pytest.approx(size_mm, rel=1e-9)
    assert abs(lo[0] + hi[0]) < 1e-9 * size_mm and abs(lo[1] + hi[1]) < 1e-9 * size_mm and abs(lo[2]) < 1e-9 * size_mm
    assert st["size_mm"] == size_mm and np.allclose(st["bbox"], [lo, hi], atol=1e-9 * size_mm)
    assert st["dense"] == (n < 48)
    rho = math.sqrt(level_radius(st["level"]) ** 2 - SLICES[slice_key][0] ** 2)
    r = np.linalg.norm(res.to_scene(v), axis=1)
    assert np.abs(r - rho).max() < 0.3 * st["voxel"], (np.abs(r - rho).max() / st["voxel"])
    # the sphere of radius rho is the longest side: the scale is size / (2 rho), up to the voxel
    assert st["scale_mm_per_unit"] == pytest.approx(size_mm / (2 * rho), rel=0.3 * st["voxel"] / rho)
    assert st["volume"] == pytest.approx(4 / 3 * math.pi * (rho * st["scale_mm_per_unit"]) ** 3, rel=0.04)
    assert st["watertight"] and st["winding_consistent"] and st["bodies"] == 1


@pytest.mark.parametrize("slice_key, size", [("rotated w0.35", (32, 24)), ("w0.35", (24, 32))])
def test_mesh_validates_against_the_tracer_on_a_rotated_slice(slice_key, size):
    """mesh vs march on the slice (tiny, non-square views): IoU over 0.97 and the depth
    errors in bound. Catches: the mesher and the tracer disagreeing on the slice frame."""
    from qjulia.march.framing import frame_scene
    from qjulia.validate.report import validate_mesh
    s = ball(48, slice_key, 30.0, c=(-0.2, 0.8, 0.0, 0.0))
    res = mesh(s, simplify=False)
    framed, _ = frame_scene(s, *size, iterations=res.stats["iterations"])
    rep, _ = validate_mesh(framed, res.to_scene(res.vertices), res.faces, level=res.level, voxel=res.voxel,
                           iterations=res.stats["iterations"], views=2, size=size, min_iou=0.97)
    assert rep.passed, rep.summary
    assert rep.summary["min_iou"] >= 0.97 and len(rep.views) >= 2


@pytest.fixture(scope="module")
def small_mesh():
    s = ball(32, "rotated w0.35", 20.0)
    return mesh(s, simplify=False)


@pytest.mark.parametrize("ext", [".STL", ".3MF", ".GLB", ".PLY", ".OBJ", ".Stl"])
def test_upper_case_extensions_write_and_read_back(small_mesh, tmp_path, ext):
    """The file keeps its name, holds the format its extension names (in any case), reads back
    to the same triangles in millimetres (GLB: metres, +Y up, converted back), and its sidecar
    NAME.EXT.json records it. Catches: the encoder looked up by the extension as typed, the
    GLB conversion keyed on '.glb' only, the sidecar named by the lower-cased path."""
    import trimesh

    from qjulia.io.sniff import check_mesh_file
    from qjulia.meshing.export import glb_to_mm
    res = small_mesh
    p = tmp_path / f"ball{ext}"
    out = res.save(p)
    assert out == p and sorted(x.name for x in tmp_path.iterdir()) == [p.name, p.name + ".json"]
    check_mesh_file(p)
    meta = read_sidecar(p)
    assert meta["stats"]["faces"] == res.faces.shape[0]
    m = trimesh.load(p, force="mesh", process=False)
    v = np.asarray(m.vertices, np.float64)
    if ext.lower() == ".glb":
        v = glb_to_mm(v)
    assert len(m.faces) == res.faces.shape[0]
    tri = np.sort(np.round(v[np.asarray(m.faces)], 3).reshape(-1, 9), axis=0)
    want = np.sort(np.round(res.vertices_f32.astype(np.float64)[res.faces], 3).reshape(-1, 9), axis=0)
    assert np.abs(tri - want).max() <= 2e-3


def test_cli_writes_and_validates_an_upper_case_glb(tmp_path, capsys):
    """qjulia mesh -o BALL.GLB then qjulia validate BALL.GLB: PASS (the validator reads the
    metres of a GLB whatever the case of its name)."""
    from qjulia.cli import main
    scene = tmp_path / "ball.toml"
    scene.write_text((EXAMPLES / "ball.toml").read_text().replace("[julia]", "[julia]\nslice = 0.35", 1))
    out = tmp_path / "BALL.GLB"
    assert main(["mesh", str(scene), "-o", str(out), "--resolution", "32", "--quiet"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    rc = main(["validate", str(scene), str(out), "--views", "2", "--size", "32x24", "--min-iou", "0.97"])
    text = capsys.readouterr().out
    assert rc == 0 and "PASS" in text, text


# ----------------------------------------------------------------------------
# bricks

def canonical(res, scene, n):
    return canonical_mesh(res, scene, n)[:2]


@pytest.fixture(scope="module")
def brick_scene():
    """The basilica-like c = (-1, 0.2) on the rotated slice at 64, a scene whose own settings
    ask for simplification (mesh.max_error 0.6 voxels)."""
    s = ball(64, "rotated w0.35", 40.0, c=(-1.0, 0.2, 0.0, 0.0), max_error=0.6)
    return s, mesh(s, simplify=False)


def test_raw_bricks_are_the_single_process_mesh(brick_scene):
    """simplify=False with bricks of 16 cells (64 bricks, most with seams): exactly the
    single-process raw mesh, even though the scene asks for simplification. Catches: the
    bricked job simplifying with --no-simplify (or the scene's max_error winning over it)."""
    from qjulia.distributed.meshjob import mesh_bricked
    s, one = brick_scene
    br = mesh_bricked(s, brick=16, simplify=False)
    assert br.stats["bricks"]["bricks_per_axis"] == 4 and not br.stats["simplified"]
    ka, fa = canonical(one, s, 64)
    kb, fb = canonical(br, s, 64)
    assert np.array_equal(ka, kb) and np.array_equal(fa, fb)


def test_simplified_bricks_are_closed_and_within_the_bound_both_ways(brick_scene):
    """The scene's own bound (0.6 voxel), per brick, both ways: the stitched mesh is closed,
    has fewer faces, and every sample is within the bound of the raw mesh, both ways."""
    from qjulia.distributed.meshjob import mesh_bricked
    from qjulia.validate.accuracy import mesh_distances
    s, one = brick_scene
    br = mesh_bricked(s, brick=16)
    assert br.stats["simplified"] and br.stats["faces"] < 0.9 * one.stats["faces"]
    c = repair.check_mesh(br.vertices, br.faces)
    assert c.ok and c.components == one.stats["components"]
    bound_mm = 0.6 * one.voxel * one.scale
    d = mesh_distances(br.vertices, br.faces, one.vertices, one.faces)
    assert d["hausdorff_mm"] <= bound_mm * 1.0001, (d, bound_mm)


def test_cli_no_simplify_reaches_the_bricked_job(tmp_path, capsys):
    """qjulia mesh --brick 16 --no-simplify on a scene whose mesh.max_error asks for
    simplification: the faces of the single-process --no-simplify mesh; without the flag,
    fewer. Catches: the CLI not passing --no-simplify to the bricked job."""
    from qjulia.cli import main
    scene = tmp_path / "s.toml"
    text = (EXAMPLES / "ball.toml").read_text()
    text = text.replace("c = [0.0, 0.0, 0.0, 0.0]", "c = [-1.0, 0.2, 0.0, 0.0]\nslice = 0.35")
    text = text.replace("[mesh]", "[mesh]\nmax_error = 0.6", 1)
    scene.write_text(text)
    faces = {}
    for name, extra in (("one", ["--no-simplify"]), ("bricks-raw", ["--no-simplify", "--brick", "16"]),
                        ("bricks", ["--brick", "16"])):
        out = tmp_path / f"{name}.stl"
        rc = main(["mesh", str(scene), "-o", str(out), "--resolution", "48", "--quiet", *extra])
        assert rc == 0, capsys.readouterr().err
        faces[name] = json.loads((tmp_path / f"{name}.stl.json").read_text())["stats"]["faces"]
    assert faces["bricks-raw"] == faces["one"] and faces["bricks"] < faces["one"], faces
