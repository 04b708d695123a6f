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
    ("[render]\nexposure = 1\n", "render.exposure: expected true or false"),
    ("[julia]\nbailout = 1.0\n", "julia.bailout: must be >= max(2, R(c))"),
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
