"""Looks: materials, DE ambient occlusion, fog, glow, transparent background, auto exposure,
and the render result's save (same writer and JSON record as the CLI)."""
import dataclasses
import json

import numpy as np
import pytest

from qjulia import Scene, render
from qjulia.io.files import OutputError
from qjulia.rendering import shade
from qjulia.scene import MATERIALS, Camera, RenderSettings

from conftest import EXAMPLES, decode_png

SIZE = 40


@pytest.fixture(scope="module")
def classic():
    s = Scene.from_toml(EXAMPLES / "classic.toml")
    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, distance=4.6),
                               render=RenderSettings(width=SIZE, height=SIZE, ssaa=1, shadows="none"))


def with_render(scene, **kw):
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, **kw))


def test_materials_all_render_and_differ(classic):
    imgs = {m: render(with_render(classic, material=m)).image for m in MATERIALS}
    for m, img in imgs.items():
        assert img.shape == (SIZE, SIZE, 3) and np.all(np.isfinite(img)) and 0 <= img.min() and img.max() <= 1
    names = sorted(imgs)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert np.abs(imgs[a] - imgs[b]).mean() > 0.02, (a, b)


def test_classic_material_matches_explicit_original_values(classic):
    """The default look equals the original hard-wired values, so old scenes render as before."""
    a = render(classic).image
    b = render(with_render(classic, material="classic", base_color=(0.8, 0.75, 0.7), background=(0.06, 0.07, 0.1),
                           background_top=(0.22, 0.26, 0.34), ambient=0.15, diffuse=0.8, specular=0.4,
                           shininess=40.0)).image
    assert np.array_equal(a, b)


def test_a_scene_key_overrides_its_material(classic):
    gold = render(with_render(classic, material="gold")).image
    darker = render(with_render(classic, material="gold", base_color=(0.1, 0.1, 0.1), palette="none")).image
    assert darker.mean() < gold.mean() - 0.02


def test_de_occlusion_open_space_crevice_and_non_finite():
    h = np.array([0.1, 0.2, 0.4])
    open_ = np.tile(h, (50, 1))                 # an exact distance in open space: de = h
    crevice = 0.3 * h                           # a wall nearby: de well below h
    de = np.vstack([open_, crevice, [np.nan, np.inf, 0.1], [-1.0, -1.0, -1.0]])
    occ = shade.de_occlusion(de, h, 1.0)
    assert np.allclose(occ[:50], 1.0)
    assert occ[50] == pytest.approx(0.3)
    assert occ[51] < occ[50] and occ[52] == 0.0     # NaN / inf count as inside, never as open
    assert np.array_equal(shade.de_occlusion(de, h, 0.0), np.ones(len(de)))


def test_de_ambient_occlusion_only_darkens(classic):
    """AO scales the ambient (and rim/reflection) terms by a factor <= 1: no pixel gets brighter,
    and the crevices get darker."""
    none = render(with_render(classic, ao="none")).image
    de = render(with_render(classic, ao="de", ao_strength=1.0)).image
    assert np.all(de <= none + 1e-12)
    assert (none - de).max() > 0.02


def backdrop(res):
    """The display colour of the backdrop behind every pixel of a 1x-supersampled render."""
    from qjulia.march.camera import PinholeCamera
    rs = res.scene.render
    cam = PinholeCamera.from_spec(res.scene.camera, rs.width, rs.height)
    look = rs.look()
    return shade.to_display(shade.background(cam.rays(), cam.up, look.background, look.background_top), rs.gamma)


def test_fog_pulls_far_surface_towards_the_backdrop(classic):
    base = render(classic)
    assert np.array_equal(render(with_render(classic, fog=0.0)).image, base.image)
    fogged = render(with_render(classic, fog=50.0))
    bg = backdrop(base)
    assert np.allclose(base.image[~base.hits.hit], bg[~base.hits.hit])
    hit = base.hits.hit
    far = hit & (base.hits.t > np.percentile(base.hits.t[hit], 50))
    assert np.abs(fogged.image - bg)[far].mean() < 0.1 * np.abs(base.image - bg)[far].mean()
    near = hit & (base.hits.t <= np.percentile(base.hits.t[hit], 1))
    assert np.abs(fogged.image - base.image)[near].mean() < np.abs(fogged.image - base.image)[far].mean()


def test_glow_lights_only_missed_rays_near_the_silhouette(classic):
    base = render(classic)
    glow = render(with_render(classic, glow=1.0))
    hit = base.hits.hit
    assert np.array_equal(glow.image[hit], base.image[hit])
    diff = (glow.image - base.image).sum(axis=-1)
    assert diff[~hit].max() > 0.1 and diff.min() >= -1e-12
    ring = ~hit & (base.hits.steps > np.percentile(base.hits.steps[~hit], 90))
    assert diff[ring].mean() > 3 * diff[~hit & ~ring].mean()


def test_transparent_background_is_alpha(classic, tmp_path):
    opaque = render(with_render(classic, ssaa=2))
    clear = render(with_render(classic, ssaa=2, transparent=True))
    assert clear.image.shape == (SIZE, SIZE, 4)
    cover = opaque.hits.hit.reshape(SIZE, 2, SIZE, 2).mean(axis=(1, 3))
    alpha = clear.image[..., 3]
    assert np.allclose(alpha, cover)
    full = cover == 1.0
    assert np.allclose(clear.image[full, :3], opaque.image[full])
    out = clear.save(tmp_path / "rgba.png")
    png = decode_png(out.read_bytes())
    assert png.shape == (SIZE, SIZE, 4)
    assert np.array_equal(png[..., 3], np.rint(alpha * 255).astype(np.uint8))


@pytest.mark.parametrize("mode", ["steps", "iterations"])
def test_auto_exposure_makes_value_maps_usable(classic, mode):
    """Without any exposure option, steps are not almost black and iterations use the range."""
    auto = render(with_render(classic, mode=mode))
    assert auto.scene.render.exposure == "auto"
    mask = auto.hits.steps > 0 if mode == "steps" else auto.hits.hit
    v = auto.image[..., 0][mask]
    lo, hi = np.percentile(v, [5, 95])
    assert hi - lo > 0.5 and 0.1 < v.mean() < 0.9
    if mode == "steps":
        fixed = render(with_render(classic, mode=mode, exposure=False)).image[..., 0][mask]
        assert fixed.mean() < 0.05 < v.mean()


def test_result_save_round_trip(classic, tmp_path):
    res = render(with_render(classic, bit_depth=16))
    out = res.save(tmp_path / "a.png", json=tmp_path / "a.json", buffers=tmp_path / "a.npz")
    png = decode_png(out.read_bytes())
    assert png.dtype == np.uint16 and np.array_equal(png, np.rint(res.image * 65535).astype(np.uint16))
    rec = json.loads((tmp_path / "a.json").read_text())
    assert rec["output"] == str(out) and rec["de_evals"] == res.stats["de_evals"]
    again = Scene.from_dict(rec["scene"])
    assert again == res.scene
    z = np.load(tmp_path / "a.npz")
    assert np.array_equal(z["mask"], res.hits.hit)


def test_result_save_keeps_auto_framing_reproducible(tmp_path):
    """The recorded scene holds the fitted distance: rendering it again gives the same image."""
    s = Scene(render=RenderSettings(width=24, height=24, shadows="none"))
    res = render(s)
    res.save(tmp_path / "a.png", json=tmp_path / "a.json")
    rec = json.loads((tmp_path / "a.json").read_text())
    assert isinstance(rec["scene"]["camera"]["distance"], float)
    assert np.array_equal(render(Scene.from_dict(rec["scene"])).image, res.image)


def test_result_save_bad_path_writes_nothing(classic, tmp_path):
    res = render(dataclasses.replace(classic, camera=Camera(position=(0, -4.6, 0), distance=4.6)))
    with pytest.raises(OutputError):
        res.save(tmp_path / "x.jpg")
    with pytest.raises(OutputError):
        res.save(tmp_path / "ok.png", json=tmp_path / "missing" / "s.json")
    assert list(tmp_path.iterdir()) == []


def test_count_percentiles_are_numpys_floats():
    """The step-count percentiles from a histogram (ao "steps" bounds, the glow's top) equal
    np.percentile's floats exactly: where both order statistics are one count, and (its
    fallback) where a percentile falls between two counts; also one value and the extremes."""
    rng = np.random.default_rng(3)
    cases = [rng.integers(0, m, n).astype(np.int32) for n, m in ((1, 5), (2, 3), (7, 400), (1000, 600), (20001, 40))]
    cases.append(np.array([3, 9], np.int32))                     # the 5th percentile of two: between them
    between = 0
    for x in cases:
        for q in ([5, 95], [99], [0, 50, 100]):
            want = [float(v) for v in np.percentile(x.astype(np.float64), q)]
            assert shade.count_percentiles(x, q) == want, (x.size, q)
            between += any(v != int(v) for v in want)
    assert between >= 2                                          # the fallback ran
    steps = rng.integers(4, 300, (30, 30)).astype(np.int32)
    hit = rng.random((30, 30)) < 0.5
    assert shade.step_bounds(steps, hit) == tuple(float(v) for v in np.percentile(steps[hit], [5, 95]))
