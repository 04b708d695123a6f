"""A small sweep of the speed-vs-error tool: error falls as the settings rise."""
import importlib.util

import numpy as np

from qjulia import Scene
from qjulia.march.camera import PinholeCamera
from conftest import EXAMPLES, ROOT

spec = importlib.util.spec_from_file_location("sve", ROOT / "tools" / "speed_vs_error.py")
sve = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sve)


def test_render_error_falls_with_epsilon(tmp_path):
    base = sve.base_render_scene(Scene.from_toml(EXAMPLES / "crane.toml"), 48)
    ref = sve.render_reference(base, 48, tmp_path)
    cam = PinholeCamera.from_spec(base.camera, 48, 48)
    errs = []
    for e in (4.0, 2.0, 1.0, 0.5, 0.25):
        res, _ = sve.timed_render(sve.with_render(base, pixel_eps=e), 1)
        errs.append(sve.render_errors(res, ref, cam)["pixel_error"])
    assert all(b <= a + 1e-9 for a, b in zip(errs, errs[1:])), errs
    assert errs[-1] < 0.05 < errs[0]
    # the cache is keyed by scene and settings: a second call loads it
    assert len(list(tmp_path.glob("render-*.npz"))) == 1
    again = sve.render_reference(base, 48, tmp_path)
    assert np.array_equal(again["hit"], ref["hit"])


def test_mesh_error_falls_with_resolution(tmp_path):
    s = Scene.from_toml(EXAMPLES / "basilica.toml")
    ref_s = sve.with_mesh(sve.with_julia(s, iterations=24), resolution=96)
    st, vr, fr = sve.run_mesh_point(ref_s, 0, tmp_path)
    errs = []
    for n in (24, 40, 64):
        st_n, v, f = sve.run_mesh_point(sve.with_mesh(s, resolution=n), 0, tmp_path)
        errs.append(sve.chamfer_hausdorff(v, f, vr, fr, n=20000)[0] / st["voxel"])
    assert errs[0] > errs[1] > errs[2], errs


def test_pareto_front():
    rows = [{"seconds": 1, "e": 5}, {"seconds": 2, "e": 3}, {"seconds": 3, "e": 4}, {"seconds": 4, "e": 1}]
    assert sve.pareto(rows, "seconds", "e") == [0, 1, 3]
