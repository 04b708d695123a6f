"""The shading kernel (qjulia.rendering.kernels) against its numpy twin (pipeline._shade,
composite, to_display) on the same traced samples, over the options that change the shading:
materials (metal, reflection, rim), palettes, every ao mode, hard and soft shadows, fog, glow,
a transparent backdrop and supersampling. The two agree to rounding (numpy's vector cos,
exp and pow against libm's, the box filter's summation order)."""
import dataclasses

import numpy as np
import pytest

from qjulia import Scene
from qjulia.march.camera import PinholeCamera
from qjulia.march.tracer import step_policy, trace
from qjulia.rendering import pipeline
from qjulia.scene import RenderSettings

from conftest import EXAMPLES

SIZE = 36

CASES = {
    "classic": dict(),
    "gold-iterations-trap-hard": dict(material="gold", palette="iterations", ao="trap", shadows="hard"),
    "porcelain-de-soft-ssaa2": dict(material="porcelain", ao="de", shadows="soft", ssaa=2),
    "jade-none-fog-glow": dict(material="jade", palette="none", ao="none", fog=0.8, glow=0.6),
    "transparent-glow-steps-ssaa3": dict(transparent=True, glow=0.5, fog=0.3, ao="steps", ssaa=3),
    "odd-non-square-ssaa3": dict(width=SIZE + 7, height=SIZE - 5, ssaa=3, shadows="hard"),
    "candy-gamma-no-ao-strength": dict(material="candy", gamma=1.8, ao="steps", ao_strength=0.0, base_color=(1, 0, 0)),
}


def samples(**kw):
    """(scene, settings, camera, hits, dirs, P, R, stats) of the classic scene at SIZE^2."""
    s = Scene.from_toml(EXAMPLES / "classic.toml")
    rs = RenderSettings(**{"width": SIZE, "height": SIZE, "shadows": "none", **kw})
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, distance=4.2), render=rs)
    rs, _ = step_policy(s.julia, rs)
    cam = PinholeCamera.from_spec(s.camera, rs.width, rs.height)
    dirs = cam.rays(rs.ssaa)
    hits, P = trace(cam, s.julia, rs, ssaa=rs.ssaa, iterations=s.julia.iterations, dirs=dirs)
    stats = pipeline._stats_of(s, rs, cam, hits, P, s.julia.iterations, 1, "numba")
    return s, rs, cam, hits, dirs, P, s.julia.slice_radius, stats


@pytest.mark.parametrize("kw", CASES.values(), ids=CASES.keys())
def test_shading_kernel_matches_its_numpy_twin(kw):
    s, rs, cam, hits, dirs, P, R, stats = samples(**kw)
    assert 0.2 < hits.hit.mean() < 0.9
    a = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats, shading="numba")
    b = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats, shading="numpy")
    assert a.shape == b.shape == (rs.height, rs.width, 4 if rs.transparent else 3)
    assert np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= 1
    assert np.max(np.abs(a - b)) < 1e-12
    assert np.ptp(a[..., :3]) > 0.2          # an image, not a flat field


def test_every_input_moves_the_kernels_image():
    """Each look value the kernel reads changes its image (none is ignored): the colours,
    coefficients and options of the twin's inputs, one at a time."""
    s, rs, cam, hits, dirs, P, R, stats = samples(material="gold", glow=0.4, fog=0.4, ao="trap")
    base = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats)
    changes = dict(material="jade", palette="iterations", ao="steps", fog=1.5, glow=0.9, gamma=1.6,
                   ambient=0.6, diffuse=0.2, specular=0.1, shininess=5.0, background=(0.5, 0.0, 0.0),
                   background_top=(0.0, 0.5, 0.0), base_color=(0.0, 0.0, 1.0), ao_strength=0.1)
    for key, val in changes.items():
        rs2 = dataclasses.replace(rs, **{key: val})
        st2 = pipeline._stats_of(s, rs2, cam, hits, P, s.julia.iterations, 1, "numba")
        img = pipeline.shaded_image(s, rs2, cam, hits, dirs, P, R, "numba", st2)
        twin = pipeline.shaded_image(s, rs2, cam, hits, dirs, P, R, "numba", st2, shading="numpy")
        assert np.abs(img - base).max() > 1e-3, key
        assert np.max(np.abs(img - twin)) < 1e-12, key


def test_numpy_box_filter_on_a_non_square_image_against_loops():
    """The twin's box filter (shade.downsample) on an (H n, W n, C) image with H != W: each
    output pixel is the mean of its own n x n block, computed here by loops."""
    from qjulia.rendering.shade import downsample
    n, h, w = 3, 4, 7
    img = np.random.default_rng(5).random((h * n, w * n, 2))
    out = downsample(img, n)
    ref = np.array([[[img[i * n:(i + 1) * n, j * n:(j + 1) * n, k].mean() for k in range(2)] for j in range(w)]
                    for i in range(h)])
    assert out.shape == (h, w, 2)
    assert np.allclose(out, ref, rtol=0, atol=1e-15)


@pytest.mark.parametrize("kw", [dict(shadows="soft", material="gold", palette="iterations"),
                                dict(shadows="hard", ao="de", ssaa=2)], ids=["soft-gold", "hard-de-ssaa2"])
def test_shadow_rays_only_where_the_light_reaches_the_face(kw, monkeypatch):
    """A light's shadow rays are marched only from the hits with n . l > 0 (the shading
    multiplies the visibility by zero elsewhere): the image is the one with every shadow ray
    marched (from the same start points, numpy's p + 4 eps n), bit for bit, and a good share
    of the rays is skipped."""
    from qjulia.march.tracer import shadow_visibility
    s, rs, cam, hits, dirs, P, R, stats = samples(**kw)
    a = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats)
    n = hits.normal[hits.hit]
    skipped = [int((n @ (np.asarray(li.direction) / np.linalg.norm(li.direction)) <= 0).sum()) for li in s.lights]
    assert max(skipped) > 0.2 * n.shape[0]
    marched = []

    def every_ray(points, normals, at, light_dirs, P, R, *, offset, backend, with_steps=False, **kw):
        start = np.take(points, at, axis=0) + np.take(normals, at, axis=0) * offset
        marched.append(start.shape[0] * len(light_dirs))
        v = np.stack([shadow_visibility(start, d, P, R, backend=backend, **kw) for d in light_dirs])
        return (v, 0) if with_steps else v

    monkeypatch.setattr(pipeline, "hit_shadow_visibility", every_ray)
    assert np.array_equal(a, pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats))
    assert marched == [n.shape[0] * len(s.lights)]


def test_shading_in_blocks_of_columns_matches_the_twin():
    """A sample row wider than the kernel's block of columns (kernels.SHADE_BLOCK) is shaded a
    block at a time, the hits numbered across the blocks as the twin numbers them."""
    from qjulia.rendering.kernels import SHADE_BLOCK
    s, rs, cam, hits, dirs, P, R, stats = samples(width=2 * SHADE_BLOCK + 37, height=2 * SHADE_BLOCK, ssaa=1,
                                                  palette="trap", fog=0.4)
    first, second = hits.hit[:, :SHADE_BLOCK].any(axis=1), hits.hit[:, SHADE_BLOCK:2 * SHADE_BLOCK].any(axis=1)
    assert (first & second).sum() > 50     # rows with hits in two blocks
    a = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats, shading="numba")
    b = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats, shading="numpy")
    assert hits.hit.sum() > 100 and np.max(np.abs(a - b)) < 1e-12


def test_shading_of_non_finite_inputs_follows_the_twin():
    """A NaN ray direction at a hit (its n . h NaN where n . l > 0), a NaN distance under fog and
    a shininess whose power overflows give the twin's colour (NaN, shown as 0; the cosine
    n . h clamped to 1), not a finite stand-in."""
    s, rs, cam, hits, dirs, P, R, stats = samples(fog=0.5, shininess=1e300, material="gold")
    hy, hx = np.argwhere(hits.hit)[len(np.argwhere(hits.hit)) // 2]
    dirs = dirs.copy()
    dirs[hy, hx] = (np.nan, 1.0, 0.0)
    t = hits.t.copy()
    hy2, hx2 = np.argwhere(hits.hit)[len(np.argwhere(hits.hit)) // 3]
    t[hy2, hx2] = np.nan
    hits = dataclasses.replace(hits, t=t)
    a = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats, shading="numba")
    b = pipeline.shaded_image(s, rs, cam, hits, dirs, P, R, "numba", stats, shading="numpy")
    assert np.max(np.abs(a - b)) < 1e-12
    assert np.all(a[hy, hx] == 0) and np.all(a[hy2, hx2] == 0)
