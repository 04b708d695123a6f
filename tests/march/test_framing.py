"""Auto-framing: the fit is exact on analytic point sets, the ball c = 0 lands where the
geometry says, and no example (at its own camera direction) touches the image border."""
import dataclasses
import math

import numpy as np
import pytest

from qjulia import render
from qjulia.march.camera import PinholeCamera, orbit_directions, orbit_spec
from qjulia.march.framing import MARGIN, fit_distance, frame_scene
from qjulia.scene import Camera, Julia, RenderSettings, Scene

from conftest import example_scenes


def border_hits(hit: np.ndarray) -> int:
    return int(hit[0].sum() + hit[-1].sum() + hit[1:-1, 0].sum() + hit[1:-1, -1].sum())


def test_fit_distance_of_a_sphere_is_the_tangent_cone():
    """Points densely on a sphere of radius r: the fitted eye sees the sphere under the
    half-angle atan((1 - margin) tan(fov / 2)), i.e. d = r / sin(that angle)."""
    r, fov = 1.3, 40.0
    pts = orbit_directions(20000) * r
    d = fit_distance(pts, (0, 0, 0), (0, -1, 0), (0, 0, 1), fov=fov, aspect=1.0)
    half = math.atan((1 - MARGIN) * math.tan(math.radians(fov / 2)))
    assert d == pytest.approx(r / math.sin(half), rel=2e-3)


def test_fit_distance_is_tight_and_contains_every_point():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(500, 3)) * (0.4, 1.0, 0.7) + (0.2, 0.0, -0.1)
    look, direction, up = np.array([0.1, 0.0, 0.0]), np.array([0.6, -0.8, 0.0]), (0, 0, 1)
    for aspect in (1.0, 16 / 9, 0.5):
        d = fit_distance(pts, look, direction, up, fov=35.0, aspect=aspect)
        h = 90
        w = int(round(h * aspect))
        cam = PinholeCamera.look_at(look + d * direction, look, up, 35.0, w, h)
        uv = cam.project(pts)
        # inside the view shrunk by the margin, and touching it on at least one side
        du = np.abs(uv[:, 0] - w / 2) / (w / 2)
        dv = np.abs(uv[:, 1] - h / 2) / (h / 2)
        worst = max(du.max(), dv.max())
        assert worst == pytest.approx(1 - MARGIN, abs=1e-9)


def test_ball_is_framed_where_the_geometry_says():
    """c = 0 is the unit ball: rendered with auto distance, its silhouette radius in pixels
    is (1 - MARGIN) of the half-height, within a pixel (the hit threshold fattens it a little)."""
    size = 96
    s = Scene(julia=Julia(c=(0, 0, 0, 0)), render=RenderSettings(width=size, height=size, shadows="none"))
    res = render(s)
    ys, xs = np.nonzero(res.hits.hit)
    radius_px = 0.5 * (xs.max() - xs.min() + 1)
    assert radius_px == pytest.approx((1 - MARGIN) * size / 2, abs=1.5)
    assert res.stats["framing"]["distance"] == pytest.approx(res.stats["camera"]["distance"])
    assert border_hits(res.hits.hit) == 0


def test_numeric_distance_is_left_alone():
    s = Scene(camera=Camera(position=(0, -2, 0), distance=7.5))
    framed, info = frame_scene(s)
    assert framed is s and info is None
    cam = PinholeCamera.from_spec(s.camera, 8, 8)
    assert np.allclose(cam.position, (0, -7.5, 0))


def test_framing_keeps_the_direction_and_up():
    s = Scene(camera=Camera(position=(1.0, -1.0, 0.5), up=(0, 0, 1)))
    framed, info = frame_scene(dataclasses.replace(s, render=RenderSettings(width=32, height=32)))
    c = framed.camera
    assert np.allclose(c.direction, s.camera.direction) and c.up == s.camera.up
    assert math.isclose(np.linalg.norm(np.subtract(c.position, c.look_at)), c.distance)
    assert info["probe_rays"] > 0 and info["probe_points"] > 0


def test_framing_numpy_backend_matches_numba():
    s = Scene(render=RenderSettings(width=24, height=24))
    a, _ = frame_scene(s, backend="numba")
    b, _ = frame_scene(s, backend="numpy")
    assert a.camera.distance == pytest.approx(b.camera.distance, rel=1e-9)


def test_off_centre_look_at_is_fitted_too():
    """look_at off the set's centre: the set sits off-centre in the image but still inside."""
    s = Scene(julia=Julia(c=(0, 0, 0, 0)), camera=Camera(look_at=(0.5, 0.0, 0.0), position=(0.5, -3.0, 0.0)),
              render=RenderSettings(width=64, height=64, shadows="none"))
    hit = render(s).hits.hit
    ys, xs = np.nonzero(hit)
    assert border_hits(hit) == 0
    assert xs.mean() < 32 - 4        # the ball (centre x = 0) is left of the look-at point


def test_zoom_magnifies_about_the_centre():
    s = Scene(julia=Julia(c=(0, 0, 0, 0)), camera=Camera(position=(0, -6.0, 0), distance=6.0),
              render=RenderSettings(width=64, height=64, shadows="none"))
    one = render(s).hits.hit
    two = render(dataclasses.replace(s, camera=dataclasses.replace(s.camera, zoom=2.0))).hits.hit
    w1 = np.nonzero(one.any(axis=0))[0]
    w2 = np.nonzero(two.any(axis=0))[0]
    assert (w2.max() - w2.min() + 1) == pytest.approx(2 * (w1.max() - w1.min() + 1), abs=2)


def test_orbit_spec_directions_and_poles():
    base = Camera(position=(0, -3, 0))
    for (az, el), want in [((0, 0), (0, -1, 0)), ((90, 0), (1, 0, 0)), ((180, 0), (0, 1, 0)),
                           ((0, 90), (0, 0, 1)), ((30, -90), (0, 0, -1))]:
        c = orbit_spec(base, az, el)   # a pole gives a valid up (no SceneError)
        assert np.allclose(c.direction, want, atol=1e-12)
        assert math.isclose(np.linalg.norm(np.subtract(c.position, c.look_at)), 3.0)
    assert orbit_spec(Camera(distance="auto"), 45, 10).distance == "auto"


@pytest.mark.parametrize("path", example_scenes(), ids=lambda p: p.stem)
def test_no_example_touches_the_border(path):
    s = Scene.from_toml(path)
    for w, h in ((48, 48), (64, 36)):
        s2 = dataclasses.replace(s, render=dataclasses.replace(s.render, width=w, height=h, ssaa=1))
        hit = render(s2).hits.hit
        assert border_hits(hit) == 0, f"{path.stem} at {w}x{h}"
        assert hit.mean() > 0.05       # and the set is not lost in the frame
