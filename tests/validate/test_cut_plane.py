"""Validation of flat-base meshes: the march side is the solid cut at the sidecar's plane,
checked against the exact cut ball (c = 0), a flat-base mesh that validates only with its
plane, and the GLB's metres read back by the validator."""
import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from qjulia.cli import main
from qjulia.march.camera import PinholeCamera
from qjulia.march.tracer import trace
from qjulia.scene import Julia, RenderSettings
from qjulia.validate.report import clip_hits, validate_mesh
from conftest import EXAMPLES


def exact_cut_ball(eye, d, r, zc):
    """First t >= 0 of rays eye + t d (M, 3) into the ball |p| <= r clipped to z >= zc."""
    out = np.full(d.shape[0], np.inf)
    b = d @ eye
    disc = b * b - (eye @ eye - r * r)
    for i in np.flatnonzero(disc > 0):
        t0, t1 = -b[i] - math.sqrt(disc[i]), -b[i] + math.sqrt(disc[i])
        # the half-space interval along the ray
        if d[i, 2] > 0:
            h0, h1 = (zc - eye[2]) / d[i, 2], np.inf
        elif d[i, 2] < 0:
            h0, h1 = -np.inf, (zc - eye[2]) / d[i, 2]
        else:
            h0, h1 = (-np.inf, np.inf) if eye[2] >= zc else (np.inf, -np.inf)
        a, z = max(t0, h0, 0.0), min(t1, h1)
        if a <= z:
            out[i] = a
    return out


@pytest.mark.parametrize("eye", [(0.0, -0.3, -3.0), (0.2, -3.0, -1.2), (0.0, -3.0, 1.5), (0.0, 0.0, 3.0)],
                         ids=["below", "low-side", "high-side", "above"])
def test_clip_hits_is_the_exact_cut_ball(eye):
    """c = 0: the set is the unit ball and DE = 0.5 |p| ln|p| exactly, so {DE <= level} is the
    ball of radius r with 0.5 r ln r = level; cut at z = -0.4 the march must find the cut
    ball's first hit on every ray, the cut face included."""
    julia = Julia(c=(0.0, 0.0, 0.0, 0.0), iterations=24, bailout=1e3)
    level, zc = 0.02, -0.4
    r = brentq(lambda x: 0.5 * x * math.log(x) - level, 1.0, 2.0)
    cam = PinholeCamera.look_at(eye, (0, 0, 0), (0, 0, 1) if abs(eye[2]) < 2.9 else (0, 1, 0), 40, 48, 48)
    rs = RenderSettings(width=48, height=48, epsilon=level, step_scale=1.0, max_steps=4096, normals="analytic")
    hits, P = trace(cam, julia, rs, refine=8)
    cut = clip_hits(cam, hits, P, level=level, cut_z=zc, radius=julia.slice_radius)
    want = exact_cut_ball(np.asarray(eye, float), cam.rays().reshape(-1, 3), r, zc)
    got = cut.t.reshape(-1)
    assert np.array_equal(np.isfinite(got), np.isfinite(want))
    fin = np.isfinite(want)
    assert fin.sum() > 100 and np.abs(got[fin] - want[fin]).max() < 2e-3
    if eye[2] < zc:   # seen from below, the cut face: its hits have z = zc and the normal -z
        face = np.abs(cut.position.reshape(-1, 3)[:, 2] - zc) < 1e-9
        assert face.sum() > 50 and np.allclose(cut.normal.reshape(-1, 3)[face], (0, 0, -1))


@pytest.fixture(scope="module")
def flat_classic(tmp_path_factory):
    """classic at its resolution (192) with a flat base: the cut is 2 % of the height, four
    voxels, which the view from below sees as a depth error of up to four voxels."""
    d = tmp_path_factory.mktemp("flat")
    out = d / "s.stl"
    assert main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--flat-base", "--no-simplify"]) == 0
    return out


def test_flat_base_mesh_validates_against_the_cut_solid(flat_classic, capsys):
    capsys.readouterr()
    rc = main(["validate", str(EXAMPLES / "classic.toml"), str(flat_classic), "--views", "6", "--size", "256x256"])
    o = capsys.readouterr().out
    assert rc == 0, o
    assert "flat base: compared with the solid cut" in o and "PASS" in o


def test_flat_base_mesh_fails_against_the_uncut_solid(flat_classic):
    """The negative control: the same mesh and views without the plane fail (the view from
    below sees the removed bottom on the march side only)."""
    import trimesh
    from qjulia import Scene
    from qjulia.march.framing import frame_scene
    st = json.loads((flat_classic.parent / "s.stl.json").read_text())["stats"]
    m = trimesh.load(flat_classic, force="mesh")
    v = (np.asarray(m.vertices) - np.asarray(st["offset_mm"])) / st["scale_mm_per_unit"]
    scene, _ = frame_scene(Scene.from_toml(EXAMPLES / "classic.toml"), 256, 256, iterations=st["iterations"])
    kw = dict(level=st["level"], voxel=st["voxel"], iterations=st["iterations"], views=6, size=(256, 256))
    uncut, _ = validate_mesh(scene, v, np.asarray(m.faces), **kw)
    cut, _ = validate_mesh(scene, v, np.asarray(m.faces), cut_z=st["cut_plane"]["z_scene"], **kw)
    assert cut.passed and not uncut.passed
    assert uncut.summary["views_failed"] == ["view05"]          # -z: the view from below
    assert cut.summary["max_depth_p95"] < 0.5 * uncut.summary["max_depth_p95"]


def test_glb_validates_from_metres(tmp_path, capsys):
    out = tmp_path / "b.glb"
    assert main(["mesh", str(EXAMPLES / "basilica.toml"), "-o", str(out), "--resolution", "96"]) == 0
    rc = main(["validate", str(EXAMPLES / "basilica.toml"), str(out), "--views", "4", "--size", "160x160"])
    assert rc == 0, capsys.readouterr().out
