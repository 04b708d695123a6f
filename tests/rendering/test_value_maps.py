"""Value maps, escape counts and colours against closed forms of the c = 0 ball.

c = 0: the set is the unit ball, |q_n| = r^(2^n) for a start point at radius r, so
* the escape count (first n with |q_n| > bailout B) is floor(log2(ln B / ln r)) + 1 for
  1 < r <= B, 0 for r > B and the iteration limit inside the ball;
* the orbit trap min |q_n| is r (r >= 1: the orbit only grows);
* the tracer stops in the shell 1 <= r <= r*, 0.5 r* ln r* = eps (the DE underestimates
  the distance to the sphere), so depth and normal maps follow from ray-sphere
  intersection.
"""
import math

import numpy as np
import pytest

from qjulia import Scene
from qjulia.march.camera import PinholeCamera
from qjulia.march.palette import orbit_colors, palette
from qjulia.fractal.params import pack_julia
from qjulia.march.tracer import point_values
from qjulia.rendering.pipeline import render
from qjulia.scene import Julia, RenderSettings
from qjulia.meshing.pipeline import mesh
from qjulia.scene import MeshSettings

B = 16.0
MAXIT = 30


def escape_count(r, bailout=B, maxit=MAXIT):
    """Closed-form escape count for c = 0 at radius r (array), and a mask of the radii whose
    log2(ln B / ln r) is within 1e-6 of an integer (rounding can go either way there)."""
    r = np.asarray(r, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.log2(np.log(bailout) / np.log(r))
        n = np.where(r > bailout, 0, np.where(r > 1, np.floor(x) + 1, maxit))
    n = np.minimum(n, maxit).astype(np.int64)
    edge = (r > 1) & (r <= bailout) & (np.abs(x - np.rint(x)) < 1e-6)
    return n, edge


def ball_scene(**render):
    rs = dict(width=64, height=48, ssaa=1, epsilon=0.05, max_steps=2000, exposure=False)
    rs.update(render)
    return Scene(julia=Julia(c=(0, 0, 0, 0), iterations=MAXIT, bailout=B), render=RenderSettings(**rs))


def rays(scene):
    cam = PinholeCamera.from_spec(scene.camera, scene.render.width, scene.render.height)
    return cam, cam.rays()


def sphere_t(eye, d, radius):
    """Entry distance (S,) of rays eye + t d into the sphere |p| = radius, and disc (S,)."""
    b = d @ eye
    disc = b * b - (eye @ eye - radius * radius)
    return -b - np.sqrt(np.maximum(disc, 0.0)), disc


def shell_radius(eps):
    r = 1.0 + 2.0 * eps
    for _ in range(60):
        r -= (0.5 * r * math.log(r) - eps) / (0.5 * math.log(r) + 0.5)
    return r


@pytest.mark.parametrize("maxit", [MAXIT, MAXIT + 1], ids=["even", "odd"])
@pytest.mark.parametrize("backend", ["numba", "scalar", "numpy"])
def test_escape_counts_at_known_radii(backend, maxit):
    """(An odd iteration limit too: the packet kernels iterate two steps per pass.)"""
    rng = np.random.default_rng(7)
    r = np.concatenate([np.linspace(0.05, 0.999, 50), np.geomspace(1.0005, 40.0, 400)])
    u = rng.normal(size=(r.size, 3))
    pts = u / np.linalg.norm(u, axis=1, keepdims=True) * r[:, None]
    de, n, trap = point_values(pts, pack_julia(Julia(c=(0, 0, 0, 0), iterations=maxit, bailout=B)),
                               backend=backend)
    want, edge = escape_count(r, maxit=maxit)
    assert np.array_equal(n[~edge], want[~edge]), np.flatnonzero(n != want)
    assert len(set(want.tolist())) > 8
    out = r >= 1
    assert np.allclose(trap[out], r[out], rtol=1e-12)
    assert np.all(de[r < 1] == 0)


def test_depth_map_is_the_sphere():
    eps = 0.002
    s = ball_scene(mode="depth", epsilon=eps)
    res = render(s)
    cam, d = rays(res.scene)                              # the camera as rendered (auto distance)
    eye = np.asarray(cam.position, float)
    dist = float(np.linalg.norm(eye))
    t1, disc = sphere_t(eye, d, 1.0)
    ts, disc_s = sphere_t(eye, d, shell_radius(eps))
    lo, hi = dist - 1.0, dist + 1.0                       # t_range: the bounding ball, R(0) = 1
    inner = disc > 0.02
    v = res.image[..., 0]
    # the hit lies between the shell and the unit sphere: the map value between their values
    assert np.all(v[inner] <= 1 - (ts[inner] - lo) / (hi - lo) + 1e-9)
    assert np.all(v[inner] >= 1 - (t1[inner] - lo) / (hi - lo) - 1e-9)
    assert np.all(v[disc_s < 0] == 0)                    # rays that miss the shell are black
    assert np.ptp(v[inner]) > 0.1 and inner.sum() > 400
    assert np.array_equal(res.image[..., 0], res.image[..., 2])


def test_normal_map_is_radial():
    s = ball_scene(mode="normals", epsilon=1e-4)
    res = render(s)
    cam, d = rays(res.scene)
    eye = np.asarray(cam.position, float)
    t1, disc = sphere_t(eye, d, 1.0)
    inner = disc > 0.05
    p = eye + t1[..., None] * d
    want = 0.5 * (p / np.linalg.norm(p, axis=-1, keepdims=True) + 1.0)
    assert np.max(np.abs(res.image[inner] - want[inner])) < 2e-3
    assert np.all(res.image[sphere_t(eye, d, shell_radius(1e-4))[1] < 0] == 0)


def test_iteration_map_and_iteration_colours():
    """The iteration map is escape count / max iterations at each hit; the shaded image with
    only ambient light of albedo palette(escape / max) is that palette, gamma applied."""
    s = ball_scene(mode="iterations")
    res = render(s)
    h = res.hits
    r = np.linalg.norm(h.position[h.hit], axis=1)
    want, edge = escape_count(r)
    assert np.array_equal(h.escape[h.hit][~edge], want[~edge])
    assert np.allclose(res.image[..., 0][h.hit][~edge], want[~edge] / MAXIT, atol=1e-12)
    assert len(set(want.tolist())) >= 2                 # the shell spans several counts
    flat = ball_scene(palette="iterations", ambient=1.0, diffuse=0.0, specular=0.0, shadows="none", ao="none")
    img = render(flat).image
    col = palette(want / MAXIT) ** (1 / flat.render.gamma)
    assert np.max(np.abs(img[h.hit][~edge] - np.clip(col[~edge], 0, 1))) < 1e-9


def test_vertex_colours_follow_the_closed_form():
    """Colours by escape iterations: the level set DE = 0.3 (a sphere of radius ~1.44) cut by
    bounds +-1, so vertices on the sphere and on the flat caps (0.99 <= r <= 1.44) span many
    counts. (Colours by orbit trap are constant for c = 0: sqrt(trap / R) >= 1 outside the
    ball and the palette clamps at 1, so c = 0 cannot test them.)"""
    s = Scene(julia=Julia(c=(0, 0, 0, 0), iterations=MAXIT, bailout=B),
              mesh=MeshSettings(resolution=32, bounds=1.0, level=0.3))
    res = mesh(s, simplify=False, colors="iterations")
    r = np.linalg.norm(res.to_scene(res.vertices), axis=1)
    n, edge = escape_count(r)
    trap = np.where(r >= 1, r, 0.0)
    want = orbit_colors(n, trap, by="iterations", escape_radius=1.0, max_iterations=MAXIT)
    assert np.ptp(r) > 0.3
    assert np.array_equal(res.colors[~edge], want[~edge])
    assert len(np.unique(want[:, :3], axis=0)) >= 5
