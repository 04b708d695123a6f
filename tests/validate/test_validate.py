import dataclasses
import json
import math

import numpy as np
import pytest

from qjulia import Scene
from qjulia.march.camera import PinholeCamera
from qjulia.cli import main
from qjulia.meshing.pipeline import mesh
from qjulia.scene import Julia, MeshSettings
from qjulia.validate.raster import MeshRasterizer
from qjulia.validate.report import validate_mesh
from conftest import EXAMPLES

SIZE = (160, 160)


def scene_at(path, n):
    s = Scene.from_toml(path)
    return dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=n))


@pytest.fixture(scope="module")
def basilica():
    s = scene_at(EXAMPLES / "basilica.toml", 96)
    return s, mesh(s, simplify=False)


def run_validation(s, res, v_scene=None, faces=None, views=6, size=SIZE):
    v = res.to_scene(res.vertices) if v_scene is None else v_scene
    f = res.faces if faces is None else faces
    rep, _ = validate_mesh(s, v, f, level=res.level, voxel=res.voxel, iterations=res.stats["iterations"],
                           views=views, size=size)
    return rep


def test_pyrender_depth_is_distance_along_the_ray():
    import trimesh
    sph = trimesh.creation.icosphere(subdivisions=6, radius=1.0)
    r = MeshRasterizer(sph.vertices, sph.faces, 101, 101)
    cam = PinholeCamera.look_at((0, -4.0, 0), (0, 0, 0), (0, 0, 1), 40.0, 101, 101)
    mask, t = r.render(cam)
    r.close()
    dirs = cam.rays()
    # analytic ray-sphere distance
    b = dirs @ cam.position
    disc = b * b - (cam.position @ cam.position - 1.0)
    exact = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    both = mask & np.isfinite(exact)
    assert np.median(np.abs(t[both] - exact[both])) < 2e-3   # icosphere facets are 1e-3 inside
    r_px = cam.focal_px * math.tan(math.asin(1 / 4.0))
    assert abs(math.sqrt(mask.sum() / math.pi) - r_px) < 1.0


def test_ball_validates_and_depth_matches_the_sphere():
    s = Scene(julia=Julia(c=(0, 0, 0, 0), iterations=12), mesh=MeshSettings(resolution=128))
    res = mesh(s, simplify=False)
    rep, images = validate_mesh(s, res.to_scene(res.vertices), res.faces, level=res.level, voxel=res.voxel,
                                iterations=12, views=14, size=(200, 200), keep_images=True)
    assert rep.passed
    assert rep.summary["min_iou"] >= 0.995
    # depth of both sides against the analytic level sphere 0.5 r ln r = level
    r = 1.0
    for _ in range(60):
        r -= (0.5 * r * math.log(r) - res.level) / (0.5 * math.log(r) + 0.5)
    hits, smask = images["scene"]
    cam = PinholeCamera.from_spec(s.camera, 200, 200)
    d = cam.rays()
    b = d @ cam.position
    disc = b * b - (cam.position @ cam.position - r * r)
    exact = -b - np.sqrt(np.maximum(disc, 0))
    inner = hits.hit & (disc > 0.05)
    err = np.abs(hits.t[inner] - exact[inner]) / res.voxel
    assert np.median(err) < 0.1 and err.max() < 0.5


def test_example_mesh_passes(basilica):
    s, res = basilica
    rep = run_validation(s, res)
    assert rep.passed, rep.summary
    assert rep.vertex_level_error["final"]["median"] < 0.1


def test_negative_control_different_c(basilica):
    s, res = basilica
    other = dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=(-0.9, 0.3, 0.1, 0.0)))
    wrong = mesh(other, simplify=False)
    rep = run_validation(s, res, v_scene=wrong.to_scene(wrong.vertices), faces=wrong.faces)
    assert not rep.passed


def test_negative_control_shift_two_voxels(basilica):
    s, res = basilica
    v = res.to_scene(res.vertices) + np.array([2 * res.voxel, 0, 0])
    rep = run_validation(s, res, v_scene=v)
    assert not rep.passed


def test_negative_control_hole(basilica):
    s, res = basilica
    v = res.to_scene(res.vertices)
    c = v[res.faces].mean(axis=1)
    # punch a hole: drop the faces within 0.25 of the point on the surface nearest the scene camera
    eye = np.asarray(s.camera.position)
    p = c[np.argmin(np.linalg.norm(c - eye, axis=1))]
    keep = np.linalg.norm(c - p, axis=1) > 0.25
    rep = run_validation(s, res, faces=res.faces[keep])
    assert not rep.passed


def test_cli_validate(tmp_path, capsys):
    out = tmp_path / "b.stl"
    assert main(["mesh", str(EXAMPLES / "basilica.toml"), "-o", str(out), "--resolution", "96"]) == 0
    rep = tmp_path / "r.json"
    imgs = tmp_path / "img"
    imgs.mkdir()
    rc = main(["validate", str(EXAMPLES / "basilica.toml"), str(out), "--views", "4", "--size", "160x160",
               "--json", str(rep), "--images", str(imgs)])
    o = capsys.readouterr().out
    assert rc == 0, o
    assert "IoU" in o and "PASS" in o
    assert len(list(imgs.glob("*.png"))) == 5
    # each figure says which surface it is against: the march at the mesh's own level (the
    # sidecar's), not the image's epsilon, and the set's boundary only when measured
    side = json.loads((tmp_path / "b.stl.json").read_text())["stats"]
    lv = f"DE = {side['level']:.4g} ({side['level'] / side['voxel']:.3g} voxel) at {side['iterations']} iterations"
    assert f"views (IoU, depth in voxels): against the ray-marched surface at the mesh's own level, {lv}" in o
    assert f"(against the mesh's own level set, {lv})" in o
    ag = json.loads(rep.read_text())["summary"]["against"]
    assert ag["image"]["per_level"] == pytest.approx(ag["image"]["epsilon"] / side["level"], rel=1e-12)
    assert "not compared: the image qjulia render shows is DE <= " in o
    assert ag["set_boundary"] is None and "the set's boundary (escape test): not measured" in o
    # a wrong scene for this mesh fails with exit 1
    rc = main(["validate", str(EXAMPLES / "basilica.toml"), str(out), "--views", "4", "--size", "160x160",
               "--c", "-0.9,0.3,0.1,0"])
    assert rc == 1


def test_cli_validate_bad_input(tmp_path, capsys):
    rc = main(["validate", str(EXAMPLES / "basilica.toml"), str(tmp_path / "none.stl")])
    assert rc == 2 and "no such mesh file" in capsys.readouterr().err
    f = tmp_path / "x.stl"
    f.write_bytes(b"solid x\nendsolid x\n")
    rc = main(["validate", str(EXAMPLES / "basilica.toml"), str(f)])
    assert rc == 2 and "sidecar not found" in capsys.readouterr().err


def test_mesh_validate_flag(tmp_path, capsys):
    out = tmp_path / "b.stl"
    js = tmp_path / "s.json"
    rc = main(["mesh", str(EXAMPLES / "basilica.toml"), "-o", str(out), "--resolution", "128", "--validate",
               "--views", "3", "--validate-size", "160x160", "--json", str(js)])
    assert rc == 0
    v = json.loads(js.read_text())["validation"]
    assert v["views"] == 4 and v["min_iou"] > 0.98 and v["max_depth_median"] < 0.5
    assert v["passed"] == (not v["views_failed"])
