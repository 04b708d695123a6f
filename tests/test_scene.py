import dataclasses
import math

import pytest

from qjulia.scene import Julia, RenderSettings, Scene, SceneError
from conftest import example_scenes


def write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_defaults_are_valid():
    s = Scene()
    assert s.julia.c == (-0.2, 0.8, 0.0, 0.0)
    assert s.render.width == 512 and s.mesh.level == "auto"


@pytest.mark.parametrize("path", example_scenes(), ids=lambda p: p.stem)
def test_examples_load(path):
    s = Scene.from_toml(path)
    assert len(s.lights) >= 1
    assert path.read_text().startswith("# ")  # a one-line comment on what it shows


def test_examples_cover_required_kinds():
    from qjulia.fractal.classify import is_dust
    scenes = [Scene.from_toml(p) for p in example_scenes()]
    connected = {s.julia.c for s in scenes if not is_dust(s.julia.c) and any(s.julia.c)}
    assert len(connected) >= 5
    assert any(is_dust(s.julia.c) for s in scenes)
    assert any(s.julia.slice != 0 or s.julia.basis is not None for s in scenes)


@pytest.mark.parametrize("text,msg", [
    ("[julia]\nc = [1, 2]\n", "julia.c: expected 4 numbers"),
    ("[julia]\nc = 'abc'\n", "julia.c: expected a list"),
    ("[julia]\niteration = 3\n", "did you mean 'iterations'"),
    ("[camera]\nfov = 190\n", "camera.fov: must be in (0, 180)"),
    ("[camera]\nfov = 0\n", "camera.fov: must be in (0, 180)"),
    ("[camera]\nup = [0, 0, 0]\n", "camera.up: must not be the zero vector"),
    ("[camera]\nposition = [0, -3, 0]\nup = [0, 1, 0]\n", "parallel to the view direction"),
    ("[camera]\nposition = [0, 0, 0]\n", "must differ from camera.position"),
    ("[render]\nwidth = 0\n", "render.width: must be >= 1"),
    ("[render]\nwidth = 'big'\n", "render.width: expected an integer"),
    ("[render]\nepsilon = -1.0\n", "render.epsilon: must be > 0"),
    ("[render]\nepsilon = 'tiny'\n", "render.epsilon"),
    ("[render]\nmode = 'fancy'\n", "render.mode: must be one of"),
    ("[mesh]\nresolution = -4\n", "mesh.resolution: must be >= 8"),
    ("[julia]\nbailout = nan\n", "julia.bailout: must be finite"),
    ("[julia]\nc = [0, inf, 0, 0]\n", "julia.c[1]: must be finite"),
    ("[camera]\nposition = [nan, 0, 0]\n", "must be finite"),
    ("[colour]\nx = 1\n", "colour: unknown key"),
    ("[[light]]\ndirection = [0, 0, 0]\n", "light.direction: must not be the zero vector"),
    ("[julia]\nslice = 5.0\n", "julia.slice: |slice| must be < R(c)"),
    ("[julia]\nbasis = [[1,0,0,0],[2,0,0,0],[0,0,1,0]]\n", "linearly dependent"),
    ("[render]\nexposure = 1\n", "render.exposure: expected true, false or \"auto\""),
    ("[camera]\ndistance = 'far'\n", "camera.distance: expected \"auto\" or a number"),
    ("[camera]\ndistance = -2.0\n", "camera.distance: must be > 0"),
    ("[camera]\nzoom = 0\n", "camera.zoom: must be > 0"),
    ("[render]\nmaterial = 'velvet'\n", "render.material: must be one of classic"),
    ("[render]\nao = 'ssao'\n", "render.ao: must be one of"),
    ("[render]\nfog = -1\n", "render.fog: must be >= 0"),
    ("[render]\nglow = nan\n", "render.glow: must be finite"),
    ("[render]\ntransparent = 'yes'\n", "render.transparent: expected true or false"),
    ("[render]\nbase_color = [1, -1, 0]\n", "render.base_color: components must be >= 0"),
    ("[julia]\nbailout = 1.0\n", "julia.bailout: must be >= max(2, R(c))"),
    ("[render]\ngamma = 1e-309\n", "render.gamma: must be within [0.1, 10]"),   # 1 / gamma = inf
    ("[render]\ngamma = 0.05\n", "render.gamma: must be within [0.1, 10]"),
    ("[render]\ngamma = 11\n", "render.gamma: must be within [0.1, 10]"),
    ("[render]\ngamma = 0\n", "render.gamma: must be > 0"),
    ("[julia]\nbailout = 1e200\n", "julia.bailout: must be <= 1e+60"),   # bailout^2 overflowed: a traceback
    ("[julia]\nbailout = 1e75\n", "julia.bailout: must be <= 1e+60"),    # the DE overflows: reads 0
])
def test_bad_values_have_one_line_messages(tmp_path, text, msg):
    with pytest.raises(SceneError) as e:
        Scene.from_toml(write(tmp_path, text))
    assert msg in str(e.value)
    assert "\n" not in str(e.value)


def test_malformed_toml(tmp_path):
    with pytest.raises(SceneError, match="malformed TOML"):
        Scene.from_toml(write(tmp_path, "[julia\nc = 1"))


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no such scene file"):
        Scene.from_toml(tmp_path / "nope.toml")


def test_replace_is_validated():
    with pytest.raises(SceneError, match="render.ssaa"):
        dataclasses.replace(RenderSettings(), ssaa=0)


def test_ssaa_up_to_sixteen():
    assert dataclasses.replace(RenderSettings(), ssaa=16).ssaa == 16
    with pytest.raises(SceneError, match="render.ssaa: must be <= 16"):
        dataclasses.replace(RenderSettings(), ssaa=17)


def test_rotated_basis_is_orthonormalised():
    j = Julia(basis=[[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0]])
    origin, basis = j.frame
    import numpy as np
    assert np.allclose(basis @ basis.T, np.eye(3), atol=1e-12)
    assert abs(j.slice_radius - j.escape_radius) < 1e-12


def test_slice_frame_normal_is_orthogonal():
    import numpy as np
    j = Julia(slice=0.3, basis=[[0.8, 0, 0, 0.6], [0, 1, 0, 0], [0, 0, 1, 0]])
    origin, basis = j.frame
    assert np.allclose(basis @ origin, 0, atol=1e-12)
    assert math.isclose(np.linalg.norm(origin), 0.3)


def test_camera_distance_auto_by_default_and_kept_eye_for_old_files(tmp_path):
    """New scenes frame automatically; a file that places the eye and says nothing of
    distance keeps its eye exactly where it was."""
    import numpy as np
    assert Scene().camera.distance == "auto"
    assert Scene.from_toml(write(tmp_path, "[julia]\niterations = 8\n")).camera.distance == "auto"
    old = Scene.from_toml(write(tmp_path, "[camera]\nposition = [0, -3.0, 4.0]\n"))
    assert old.camera.distance == 5.0 and np.allclose(old.camera.eye, (0, -3, 4))
    fixed = Scene.from_toml(write(tmp_path, "[camera]\nposition = [0, -3.0, 4.0]\ndistance = 10.0\n"))
    assert np.allclose(fixed.camera.eye, (0, -6, 8))
    auto = Scene.from_toml(write(tmp_path, "[camera]\nposition = [0, -3.0, 4.0]\ndistance = 'auto'\n"))
    assert auto.camera.distance == "auto" and np.allclose(auto.camera.direction, (0, -0.6, 0.8))


def test_zoom_narrows_the_field_of_view():
    from qjulia.scene import Camera
    c = Camera(fov=40.0, zoom=2.0)
    assert math.isclose(math.tan(math.radians(c.view_fov) / 2), math.tan(math.radians(20.0)) / 2)
    assert Camera(fov=40.0).view_fov == 40.0


@pytest.mark.parametrize("path", example_scenes(), ids=lambda p: p.stem)
def test_examples_frame_automatically(path):
    s = Scene.from_toml(path)
    assert s.camera.distance == "auto"


def test_classic_material_is_the_original_look_and_the_default():
    from qjulia.scene import MATERIALS
    rs = RenderSettings()
    assert rs.material == "classic"
    look = rs.look()
    assert look == MATERIALS["classic"]
    assert (look.base_color, look.background, look.background_top) == ((0.8, 0.75, 0.7), (0.06, 0.07, 0.1),
                                                                      (0.22, 0.26, 0.34))
    assert (look.ambient, look.diffuse, look.specular, look.shininess) == (0.15, 0.8, 0.4, 40.0)
    assert look.metal == look.reflect == look.rim == 0.0


def test_explicit_look_keys_override_the_material():
    rs = RenderSettings(material="gold", specular=0.25, background=(0.5, 0.5, 0.5))
    look = rs.look()
    assert look.specular == 0.25 and look.background == (0.5, 0.5, 0.5)
    assert look.metal > 0 and look.base_color == RenderSettings(material="gold").look().base_color


def test_to_dict_round_trips_and_omits_unset_keys():
    s = Scene.from_toml(example_scenes()[0])
    d = s.to_dict()
    assert "base_color" not in d["render"] and isinstance(d["light"], list)
    assert Scene.from_dict(d) == s


def test_the_bailout_ceiling_keeps_the_distance_estimate():
    """At julia.bailout's ceiling the DE reads 0 ("on the surface") no more often than at a
    bailout of 1e10 (past about 1e70 the orbit's |q|^2 ~ bailout^4 overflows it: 3 % of the
    points at 1e75)."""
    import numpy as np
    from qjulia.fractal import reference
    from qjulia.scene import MAX_BAILOUT, Julia
    p = np.random.default_rng(0).uniform(-2, 2, (20000, 3))
    zeros = [int((reference.de(p, Julia(c=(-0.2, 0.8, 0, 0), iterations=50, bailout=b)) == 0).sum())
             for b in (1e10, MAX_BAILOUT)]
    assert zeros[1] <= 1.05 * zeros[0] + 5, zeros
