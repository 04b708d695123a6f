"""The render invariants over a matrix of non-default settings: supersampling 1 and 3, rays
that run out of steps, the 3D slice at w = 0, at w = 0.35 and on a rotated basis, odd and
non-square image sizes. Images stay tiny (at most 23 x 17 pixels).

* hit mask vs oracle: c = 0 is the unit 4D ball exactly (DE = 0.5 |q| ln |q|), so the slice
  at offset w0 along any unit normal of any orthonormal basis is the ball of radius
  sqrt(r^2 - w0^2) with 0.5 r ln r = eps: every sample ray hits iff it passes closer to the
  origin than that, at the depth where it enters it; a pixel's alpha is the share of its
  samples that hit;
* numpy twin = numba: the tracer's every buffer, also for rays that exhaust max_steps;
* tiles = whole image: a tiled render equals the one-piece render pixel for pixel.

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import dataclasses
import math

import numpy as np
import pytest

from conftest import EXAMPLES, decode_png
from qjulia import Scene, render
from qjulia.march.camera import PinholeCamera
from qjulia.march.tracer import trace
from qjulia.rendering.image import encode_png
from oracles.quaternion import ball_level_radius as level_radius

EPS = 2e-3
BASIS = ((0.8, 0.0, 0.0, 0.6), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))
SLICES = {"w0": (0.0, None), "w0.35": (0.35, None), "rotated w0.35": (0.35, BASIS)}
SIZES = [(21, 13), (17, 23)]




def sample_rays(cam, n):
    """Unit rays through the sample centres, from the pinhole model: sample (i, j) of pixel
    (r, c) sits at ((c + (j + 0.5) / n), (r + (i + 0.5) / n)) pixels from the image's top left
    corner; the image centre is on the forward axis, one pixel is 1 / focal_px across."""
    H, W = cam.height * n, cam.width * n
    x = ((np.arange(W) + 0.5) / n - cam.width / 2) / cam.focal_px
    y = -((np.arange(H) + 0.5) / n - cam.height / 2) / cam.focal_px
    d = (np.asarray(cam.forward)[None, None] + x[None, :, None] * np.asarray(cam.right)[None, None]
         + y[:, None, None] * np.asarray(cam.up)[None, None])
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def scene(c=(0.0, 0.0, 0.0, 0.0), *, slice_key="w0", width=21, height=13, ssaa=1, **rk):
    w0, basis = SLICES[slice_key]
    s = Scene.from_toml(EXAMPLES / "ball.toml")
    julia = dataclasses.replace(s.julia, c=c, slice=w0, basis=basis, iterations=30, bailout=1e3)
    kw = dict(width=width, height=height, ssaa=ssaa, shadows="none", ao="none")
    kw.update(rk)
    return dataclasses.replace(s, julia=julia, render=dataclasses.replace(s.render, **kw))


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("slice_key", SLICES)
@pytest.mark.parametrize("ssaa", [1, 3])
def test_hit_mask_and_depth_are_the_slice_of_the_4d_ball(ssaa, slice_key, size):
    """Every sample's hit and depth, and every pixel's alpha, against the exact ball of the
    slice. Catches: the slice offset ignored or applied twice, a basis not orthonormalised
    or its rows swapped, supersampled rays through the wrong sub-pixel centres or rows and
    columns swapped on a non-square image, the alpha averaged over the wrong samples."""
    w, h = size
    res = render(scene(slice_key=slice_key, width=w, height=h, ssaa=ssaa, epsilon=EPS, transparent=True,
                       max_steps=4096))
    n = ssaa
    cam = PinholeCamera.from_spec(res.scene.camera, w, h)
    d = sample_rays(cam, n)
    assert res.hits.hit.shape == (h * n, w * n) and res.image.shape == (h, w, 4)
    eye = np.asarray(cam.position, float)
    rho = math.sqrt(level_radius(EPS) ** 2 - SLICES[slice_key][0] ** 2)
    along = -(d @ eye)                                    # the ray's closest approach to the origin
    b = np.linalg.norm(eye[None, None, :] + along[..., None] * d, axis=-1)
    want = (b < rho) & (along > 0)
    clear = np.abs(b - rho) > 0.01 * rho                  # grazing rays may go either way
    assert want.any() and (~want).any() and clear.mean() > 0.8
    assert np.array_equal(res.hits.hit[clear], want[clear])
    deep = want & (b < 0.9 * rho)
    t_in = along - np.sqrt(np.maximum(rho * rho - b * b, 0.0))
    assert np.all(np.abs(res.hits.t[deep] - t_in[deep]) < 5 * EPS), np.abs(res.hits.t[deep] - t_in[deep]).max()
    # alpha: the share of each pixel's samples that hit (pixels whose samples are all clear)
    share = want.reshape(h, n, w, n).mean(axis=(1, 3))
    ok = clear.reshape(h, n, w, n).all(axis=(1, 3))
    assert ok.mean() > 0.6
    assert np.allclose(res.image[..., 3][ok], share[ok], atol=1e-9)


TWIN_CASES = [
    # (c, slice, ssaa, max_steps, size)
    ((0.0, 0.0, 0.0, 0.0), "rotated w0.35", 3, 4096, (17, 23)),
    ((0.0, 0.0, 0.0, 0.0), "w0.35", 3, 5, (21, 13)),
    ((-0.2, 0.8, 0.0, 0.0), "w0", 1, 6, (23, 17)),
    ((-0.2, 0.8, 0.0, 0.0), "rotated w0.35", 3, 512, (13, 9)),
    ((-1.0, 0.2, 0.0, 0.0), "w0.35", 3, 7, (11, 15)),
]


@pytest.mark.parametrize("c, slice_key, ssaa, max_steps, size", TWIN_CASES,
                         ids=lambda x: str(x).replace(" ", ""))
def test_numpy_twin_equals_numba_on_non_default_settings(c, slice_key, ssaa, max_steps, size):
    """The tracer's buffers from the packet kernels and the numpy twin, sample for sample.
    With a handful of steps many rays run out of them: those are hits (status 2), in both.
    Catches: an exhausted ray a miss in one twin, its depth or step count off by one step,
    the slice or basis packed differently for one backend, supersampled rays differing."""
    w, h = size
    s = scene(c, slice_key=slice_key, width=w, height=h, ssaa=ssaa, max_steps=max_steps)
    framed = render(s).scene
    cam = PinholeCamera.from_spec(framed.camera, w, h)
    a, _ = trace(cam, framed.julia, framed.render, ssaa=ssaa, backend="numba")
    b, _ = trace(cam, framed.julia, framed.render, ssaa=ssaa, backend="numpy")
    assert a.hit.shape == (h * ssaa, w * ssaa)
    for k in ("hit", "status", "steps", "iterations", "escape"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    m = a.hit
    assert np.allclose(a.t[m], b.t[m], rtol=1e-12, atol=0)
    out = a.status == 2
    if max_steps < 100:
        assert out.sum() >= 5 and np.all(a.hit[out]) and np.all(a.steps[out] == max_steps)
        assert render(s).stats["exhausted_rays"] == int(out.sum())
    else:
        assert not out.any()


TILE_CASES = {
    "ssaa3 rotated soft shadows ao steps": dict(ssaa=3, slice_key="rotated w0.35", shadows="soft", ao="steps",
                                                width=23, height=17, c=(-0.2, 0.8, 0.0, 0.0)),
    "exhausting rays ao de glow": dict(ssaa=1, slice_key="w0.35", max_steps=8, ao="de", glow=0.4,
                                       width=19, height=11, c=(-1.0, 0.2, 0.0, 0.0)),
    "ssaa3 steps map": dict(ssaa=3, slice_key="w0", mode="steps", max_steps=12, width=13, height=21,
                            c=(-0.2, 0.8, 0.0, 0.0)),
}


@pytest.mark.parametrize("case", TILE_CASES)
def test_tiles_assemble_to_the_whole_image_on_non_default_settings(case, tmp_path):
    """Tiles of 8 pixels (partial tiles at both far edges of an odd, non-square image) equal
    the one-piece render exactly. Catches: a tile's supersampled rays offset by a sample, a
    tile normalising its step counts or DE occlusion by its own statistics instead of the
    image's, rows and columns of the window swapped, a tile's exhausted rays not counted."""
    from qjulia.distributed.tiles import render_tiled
    kw = dict(TILE_CASES[case])
    s = scene(kw.pop("c"), **kw)
    st = render_tiled(s, tmp_path / "t.png", tile=8)
    assert st["tiles"] == -(-s.render.width // 8) * -(-s.render.height // 8)
    whole = render(s)
    tiled = decode_png((tmp_path / "t.png").read_bytes())
    assert tiled.shape[:2] == (s.render.height, s.render.width)
    assert np.array_equal(tiled, decode_png(encode_png(whole.image, s.render.bit_depth)))
    # and the counts summed over the tiles are the whole image's
    assert st["rays"] == whole.stats["rays"] == s.render.width * s.render.height * s.render.ssaa ** 2
    assert st["exhausted"] == whole.stats["exhausted_rays"]
    assert st["hit_fraction"] == pytest.approx(whole.stats["hit_fraction"], abs=1e-12)
    if s.render.max_steps < 100:
        assert st["exhausted"] > 0
