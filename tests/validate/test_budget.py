"""Errors in the user's units and error budgets.

The metrics are checked against values worked out by hand; the certified reference ladder
must converge (its steps shrink); the budgets are checked on a scene the shipped cost model
never saw (examples/spiral.toml; the model is fitted on classic, crane and basilica): the
budget is met when measured against a certified reference.
"""
import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from qjulia import Scene, render
from qjulia.march.framing import frame_scene
from qjulia.validate import accuracy as A
from qjulia.validate import budget as B
from conftest import EXAMPLES

HELD_ASIDE = EXAMPLES / "spiral.toml"


def small(path, size=96):
    s = Scene.from_toml(path)
    s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=size, height=size, ssaa=1,
                                                          shadows="none"))
    return frame_scene(s)[0]


def test_psnr_and_ssim_against_hand_values():
    a = np.full((8, 8, 3), 100, np.uint8)
    b = a.copy()
    assert A.psnr(a, b) == math.inf and A.ssim(a, b) == pytest.approx(1.0)
    b[0, 0, 0] = 110                       # MSE = 100 / 192
    assert A.psnr(a, b) == pytest.approx(10 * math.log10(255 ** 2 * 192 / 100))
    rng = np.random.default_rng(0)
    noisy = np.clip(a + rng.normal(0, 20, a.shape), 0, 255).astype(np.uint8)
    assert A.ssim(a, noisy) < 0.9
    # display8 rounds exactly as the PNG writer
    img = np.array([[[0.4 / 255, 1.6 / 255, np.nan]]])
    assert A.display8(img).tolist() == [[[0, 2, 0]]]
    assert A.display8(np.array([[[2.0, -1.0, 0.999]]])).tolist() == [[[255, 0, 255]]]


def test_per_pixel_hits_majority_and_mean_depth():
    hit = np.array([[1, 1, 0, 0], [1, 0, 0, 1]], bool)
    t = np.array([[1.0, 3.0, 9.0, 9.0], [5.0, 9.0, 9.0, 7.0]])
    ph, pt = A.per_pixel_hits(hit, t, 2)
    assert ph.tolist() == [[True, False]]        # 3 of 4, then 1 of 4
    assert pt[0, 0] == pytest.approx(3.0) and pt[0, 1] == math.inf


def test_depth_error_is_in_pixel_footprints():
    ref = A.RenderReference(np.zeros((2, 2, 3), np.uint8), np.ones((2, 2), bool), np.full((2, 2), 4.0), 0.01, {}, 0, 0)
    t = np.full((2, 2), 4.0)
    t[0, 0] = 4.0 + 3 * 4.0 * 0.01               # three footprints behind
    hit = np.array([[True, True], [True, False]])
    e = A.render_errors(np.zeros((2, 2, 3), np.uint8), hit, t, ref)
    assert e["depth_mean_px"] == pytest.approx(1.0) and e["iou"] == pytest.approx(0.75)
    assert e["psnr_db"] == math.inf


def test_reference_ladder_converges():
    """The certified ladder (qjulia.validate.reference): successive levels agree better and
    better, and the plain default render is far further from the finest than its last step."""
    from qjulia.validate import reference as R
    s = small(EXAMPLES / "classic.toml", 64)
    memo = {}
    refs = [R.reference_level(s, k, memo=memo) for k in range(1, 6)]
    steps = [R._db(R._rms_step(a, b, a.mask & b.mask)) for a, b in zip(refs, refs[1:])]
    assert steps[-1] > steps[0] + 6, steps                        # the steps shrink along the ladder
    r = render(s)
    e = A.psnr(A.display8(r.image)[..., :3], A.display8(refs[-1].image)[..., :3])
    assert e < steps[-1] - 10


def test_shipped_model_never_saw_the_held_aside_scene():
    m = B.load_model()
    trained = {k.split("@")[0] for k in m["render"]["trained_on"]}
    assert HELD_ASIDE.stem not in trained and HELD_ASIDE.stem not in m["mesh"]["trained_on"]
    assert len(m["render"]["candidates"]) == len(B.RENDER_CANDIDATES)


def test_render_budget_met_on_held_aside_scene():
    """On a scene the model never saw: --target-psnr's path (meet_render) meets the budget as
    measured against a certified reference, and an independent re-measurement agrees. (At 22 dB
    no setting of spiral at 40x40 has a figure that settles: the first choice, ssaa 1 at 1/8 px,
    read 22.12 dB at level 9 after moves of 0.29 then 0.21 dB, met only under the one-refinement
    figure test; the finer tries fall 0.3-1.1 dB a level. At 21 dB, ssaa 1 at 1/4 px is certified
    at level 8 after moves of 0.20 and 0.21 dB.)"""
    from qjulia.validate.reference import measure
    s, target = small(HELD_ASIDE, 40), 21.0
    res, info = B.meet_render(s, target, cache_dir=None)
    assert info["met"] and info["certified"] and info["psnr_db"] >= target, info
    hit, t = A.per_pixel_hits(res.hits.hit, res.hits.t, info["ssaa"])
    last = info["tries"][-1]
    again = measure(res.image[..., :3], hit, t, res.scene,
                    (info["ssaa"], info["pixel_eps"], info["step_scale"], info["iterations"]),
                    max_level=last["reference_level"] if last["extra_levels"] else None)
    assert again.psnr_db == pytest.approx(info["psnr_db"], abs=1e-9) and again.certified == info["certified"] is True
    # the cost it reports is every setting it rendered; the render returned is the last (met)
    assert info["de_evals_total"] == sum(r["de_evals"] for r in info["tries"]) > 0 and info["probe_de_evals"] > 0
    assert res.stats["de_evals"] == info["tries"][-1]["de_evals"]


def test_render_budget_cost_rises_with_the_target():
    s = small(HELD_ASIDE, 64)
    costs = [B.choose_render(s, t)[1]["predicted_cost"] for t in (15.0, 25.0, 35.0)]
    assert costs[0] <= costs[1] <= costs[2] and costs[0] < costs[2]


def test_probe_stride_is_odd_and_keeps_enough_rays():
    for w, h in ((40, 40), (96, 96), (256, 256), (1920, 1080), (97, 31)):
        st = B.probe_stride(w, h)
        assert st % 2 == 1 and (st == 1 or (w // st) * (h // st) >= B.PROBE_PIXELS)
        assert (w // (st + 2)) * (h // (st + 2)) < B.PROBE_PIXELS     # the largest such stride
    assert B.probe_stride(40, 40) == 1 and B.probe_stride(96, 96) == 3


def test_probe_lattice_rays_are_the_image_rays_at_its_threshold():
    """The probe's lattice image traces every s-th ray of the image (the same directions as the
    image's pixels s apart about the centre) at the image's per-ray hit threshold."""
    from qjulia.march.camera import PinholeCamera
    s = small(HELD_ASIDE, 99)
    st = B.probe_stride(99, 99)
    assert st == 3
    lat = B._lattice_scene(s, st)
    full = PinholeCamera.from_spec(s.camera, 99, 99)
    cam = PinholeCamera.from_spec(lat.camera, lat.render.width, lat.render.height)
    assert (cam.width, cam.height) == (33, 33)
    idx = np.arange(33) * st + st // 2
    np.testing.assert_allclose(cam.rays(1), full.rays(1, rows=idx, cols=idx), atol=1e-12)
    e = B._lattice_candidate((1, 0.5, 12), st)[1]
    assert e * cam.pixel_angle == pytest.approx(0.5 * full.pixel_angle, rel=1e-12)


@pytest.mark.parametrize("w,h,zoom", [(300, 201, 1.0), (1920, 1080, 2.5), (257, 256, 1.0)])
def test_probe_lattice_rays_land_on_image_rays_at_any_size(w, h, zoom):
    """Non-square sizes, odd leftovers of pixels and a zoom: every lattice ray is one of the
    image's rays (the lattice keeps an even number of pixels over on each side)."""
    import dataclasses
    from qjulia.march.camera import PinholeCamera
    s = small(HELD_ASIDE, 99)
    s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=w, height=h),
                            camera=dataclasses.replace(s.camera, zoom=zoom))
    st = B.probe_stride(w, h)
    assert st > 1
    lat = B._lattice_scene(s, st)
    lw, lh = lat.render.width, lat.render.height
    assert lw * lh >= B.PROBE_PIXELS and (w - st * lw) % 2 == 0 and (h - st * lh) % 2 == 0
    full = PinholeCamera.from_spec(s.camera, w, h)
    cam = PinholeCamera.from_spec(lat.camera, lw, lh)
    rows = np.arange(lh) * st + (st - 1) // 2 + (h - st * lh) // 2
    cols = np.arange(lw) * st + (st - 1) // 2 + (w - st * lw) // 2
    np.testing.assert_allclose(cam.rays(1), full.rays(1, rows=rows, cols=cols), atol=1e-12)


def test_probe_is_a_cheap_unbiased_sample_of_the_image():
    """eps_mse of the lattice is within its stated 95 % bar of the whole image's figure (the MSE
    between the two probe settings over every pixel), at a fraction of a render's cost."""
    s = small(HELD_ASIDE, 99)
    p = B.render_probe(s)
    ims = [A.display8(render(B.apply_render(s, c)).image)[..., :3].astype(np.float64) for c in B.PROBE_SETTINGS]
    whole = float(((ims[0] - ims[1]) ** 2).mean())
    assert p["stride"] == 3 and p["pixels"] == 33 * 33 and whole > 0
    assert abs(p["eps_mse"] - whole) <= p["eps_mse_half_width_95"] < whole, (p, whole)
    full_cost = render(B.apply_render(s, B.PROBE_SETTINGS[0])).stats["de_evals"]
    assert p["de_evals"] < 0.5 * full_cost


def test_probe_lattice_shades_as_the_image_with_shadows(monkeypatch):
    """With shadows, every lattice pixel of the probe is shaded as the image's pixel on the same
    ray: its shadow rays start and stop at the image's offset (the lattice's median hit distance
    times the image's pixel angle), not at s times it (the lattice camera's own: an MSE of 19
    and 112 against the image here)."""
    s = small(HELD_ASIDE, 99)
    s = dataclasses.replace(s, render=dataclasses.replace(s.render, shadows="hard"))
    seen, plain = [], B.render
    monkeypatch.setattr(B, "render", lambda sc, **kw: seen.append(plain(sc, **kw)) or seen[-1])
    p = B.render_probe(s)
    assert p["stride"] == 3 and len(seen) == len(B.PROBE_SETTINGS)
    idx = np.arange(33) * 3 + 1
    for r, cand in zip(seen, B.PROBE_SETTINGS):
        full = A.display8(render(B.apply_render(s, cand)).image)[..., :3].astype(np.float64)
        lat = A.display8(r.image)[..., :3].astype(np.float64)
        assert float(((lat - full[np.ix_(idx, idx)]) ** 2).mean()) < 1.0, cand


def test_probe_grad_feature_follows_the_image_at_any_size():
    """grad_mse is the image's per-pixel high-frequency content up to a factor that does not
    depend on the image size: its ratio to the whole image's mean squared neighbour difference
    moves by under 25 % from 96 to 256 pixels (s = 3 to 7; the lattice's raw neighbour
    difference, rays s pixels apart, moved by 37 %)."""
    ratios = []
    for size in (96, 256):
        s = small(HELD_ASIDE, size)
        p = B.render_probe(s)
        im = A.display8(render(B.apply_render(s, B.PROBE_SETTINGS[1])).image)[..., :3].astype(np.float64)
        dx, dy = np.diff(im, axis=1), np.diff(im, axis=0)
        ratios.append(p["grad_mse"] / (((dx ** 2).sum() + (dy ** 2).sum()) / (dx.size + dy.size)))
    assert [B.probe_stride(n, n) for n in (96, 256)] == [3, 7]
    assert 0.8 < ratios[1] / ratios[0] < 1.25, ratios


@pytest.mark.parametrize("fov,zoom", [(40.0, 1e5), (40.0, None), (None, 1.0), (None, None)])
def test_probe_lattice_camera_is_valid_for_any_valid_camera(fov, zoom):
    """At the validator's limits (the narrowest fov, the largest zoom, both at once) the lattice
    camera is a valid camera and its rays (the image's rows of it) land on the image's, within
    1/200 of a pixel (at the narrowest view, 1e-9 degrees, one float64 ulp of a direction is
    about 1/800 of a pixel)."""
    from qjulia.march.camera import PinholeCamera
    from qjulia.scene import MAX_ZOOM, MIN_FOV
    fov = MIN_FOV if fov is None else fov
    zoom = MAX_ZOOM if zoom is None else zoom
    s = small(HELD_ASIDE, 100)
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, fov=fov, zoom=zoom))
    st = B.probe_stride(100, 100)
    lat = B._lattice_scene(s, st)
    pad = B._lattice_pad(s, lat, st)
    assert st == 3 and (lat.render.width, lat.render.height - 2 * pad) == (32, 32)
    assert pad == (1 if fov == MIN_FOV else 0)
    full = PinholeCamera.from_spec(s.camera, 100, 100)
    d = PinholeCamera.from_spec(lat.camera, lat.render.width, lat.render.height).rays(1)[pad:lat.render.height - pad]
    z = d @ full.forward
    at = np.arange(32) * st + (st - 1) // 2 + 2 + 0.5 - 50.0   # pixel centres about the image's centre
    np.testing.assert_allclose((d @ full.right) / z * full.focal_px, np.broadcast_to(at, (32, 32)), atol=5e-3)
    np.testing.assert_allclose(-(d @ full.up) / z * full.focal_px, np.broadcast_to(at[:, None], (32, 32)), atol=5e-3)
    if zoom == 1e5 or (fov == MIN_FOV and zoom == 1.0):
        # zoom 1e5: a SceneError before (the lattice's fov under the validator's minimum);
        # the narrowest fov: the padded rows are dropped (1088 pixels if they were kept)
        p = B.render_probe(s)
        assert p["pixels"] == 32 * 32 and p["eps_mse"] >= 0


def test_budget_refuses_nonsense():
    s = small(HELD_ASIDE, 32)
    for bad in (0.0, -3.0, math.nan, math.inf):
        with pytest.raises(B.BudgetError):
            B.choose_render(s, bad)
        with pytest.raises(B.BudgetError):
            B.choose_mesh(s, bad)


def test_mesh_budget_met_on_held_aside_scene():
    """A loose tolerance (a coarse grid, so that the test's reference at 256 resolves it):
    the printed mesh is within it of the fine mesh, in mm, both ways."""
    from qjulia.meshing.pipeline import mesh
    s = Scene.from_toml(HELD_ASIDE)
    tol = 10.0
    chosen, info = B.choose_mesh(s, tol)
    assert info["met_prediction"] and info["resolution"] <= 128
    res = mesh(chosen, max_error_mm=info["simplify_tolerance_mm"] or None)
    ref = mesh(dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=256),
                                   julia=dataclasses.replace(s.julia, iterations=24)), simplify=False)
    mm = ref.stats["scale_mm_per_unit"]
    d = A.mesh_distances(res.to_scene(res.vertices), res.faces, ref.to_scene(ref.vertices), ref.faces, mm_per_unit=mm)
    assert d["hausdorff_mm"] <= tol, (info, d)
    finer = B.choose_mesh(s, tol / 3)[1]
    assert finer["resolution"] > info["resolution"]


def _qjulia(*args, cwd):
    return subprocess.run([sys.executable, "-m", "qjulia", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_budgets(tmp_path):
    """--quality draft: rendered, measured against a certified reference, and the line says
    met exactly when the measured figure in the stats is at least the target. (--quality good,
    25 dB, is not met at 24x18 on spiral: its first try read 28.72 dB at level 8 after moves of
    0.42 then 0.21 dB, certified only by the one-refinement figure test; every finer try's figure
    falls 0.4-1.3 dB a level.)"""
    out = tmp_path / "q.png"
    p = _qjulia("render", str(HELD_ASIDE), "-o", str(out), "--size", "24x18", "--quality", "draft",
                "--json", str(tmp_path / "q.json"), "--reference-cache", str(tmp_path / "refs"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rec = json.loads((tmp_path / "q.json").read_text())
    b = rec["budget"]
    assert b["target_psnr_db"] == B.QUALITY_DB["draft"] == 20.0
    assert b["psnr_db"] == rec["measured_error"]["psnr_db"]
    assert (b["psnr_db"] >= 20.0 and b["certified"]) == b["met"] == ("budget 20 dB met as measured" in p.stdout)
    assert b["certified"] == rec["measured_error"]["certified"] and ("NOT met" in p.stdout) == (not b["met"])
    assert b["met"] and f"{b['psnr_db']:.2f} dB" in p.stdout
    assert "measured against reference level" in p.stdout and list((tmp_path / "refs").glob("ref-*.npz"))
    assert "render: try 1 trace:" in p.stderr and "render: reference " in p.stderr   # each try's render reports
    for args in (("--target-psnr", "-3"), ("--target-psnr", "nan"), ("--target-psnr", "30", "--tile", "16")):
        p = _qjulia("render", str(HELD_ASIDE), "-o", str(tmp_path / "bad.png"), *args, cwd=tmp_path)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--target-psnr" in p.stderr
        assert not (tmp_path / "bad.png").exists()
    p = _qjulia("mesh", str(HELD_ASIDE), "-o", str(tmp_path / "bad.stl"), "--tolerance", "0.5", "--resolution", "64",
                cwd=tmp_path)
    assert p.returncode == 2 and "--tolerance" in p.stderr and not (tmp_path / "bad.stl").exists()
    p = _qjulia("mesh", str(HELD_ASIDE), "-o", str(tmp_path / "bad.stl"), "--tolerance", "0", cwd=tmp_path)
    assert p.returncode == 2 and "--tolerance" in p.stderr and not (tmp_path / "bad.stl").exists()


def _try(psnr, low, high, certified=True, why_not=None, ssaa=2, step_psnr=45.0, delta=-0.1, level=9):
    return {"ssaa": ssaa, "pixel_eps": 0.125, "step_scale": 1.0, "iterations": 24, "psnr_db": psnr, "psnr_low_db": low,
            "psnr_high_db": high, "certified": certified, "why_not": why_not, "step_psnr_db": step_psnr,
            "delta_db": delta, "reference_level": level, "extra_levels": 0, "de_evals": 1}


def _budget(target, psnr, low, high, predicted, why="met", certified=True, why_not=None, best_certified="same",
            **kw):
    """meet_render's info for tries whose best measured try has these figures (the returned
    render's: met when certified at or above the target); best_certified: a try record, None,
    or "same" (the best measured one, when it is certified)."""
    bm = _try(psnr, low, high, certified, why_not, **kw)
    bc = (bm if certified else None) if best_certified == "same" else best_certified
    met = bool(certified and psnr >= target)
    return {"target_psnr_db": target, "met": met, "psnr_db": psnr, "psnr_low_db": low, "psnr_high_db": high,
            "certified": certified, "why_not": why_not, "ssaa": bm["ssaa"], "pixel_eps": 0.125, "step_scale": 1.0,
            "iterations": 24, "predicted_psnr_db": predicted, "why_stopped": why, "tries": [{}, bm],
            "best_measured": bm, "best_certified": bc}


@pytest.mark.parametrize("case", [
    # met: certified, at or above the target (the lower bound under it said so)
    dict(target=30, psnr=31.0, low=30.5, high=31.4, pred=29.0, why="met"),
    dict(target=30, psnr=30.2, low=29.1, high=31.0, pred=35.0, why="met"),
    # below the target, certified (then the best measured is the best certified)
    dict(target=30, psnr=29.0, low=28.0, high=30.0, pred=33.0, why="limit"),
    dict(target=40, psnr=37.5, low=36.9, high=38.0, pred=41.0, why="stalled"),
    # measured above the target, uncertified: the 40 dB case at 256x256 (levels 14, 15: the figure
    # still moving 0.26 dB), with the best certified try ssaa 12 at 38.6 dB
    dict(target=40, psnr=40.04, low=38.9, high=41.1, pred=39.1, why="limit", certified=False, why_not="figure",
         ssaa=16, delta=-0.26, level=15, best_certified=_try(38.6, 38.1, 39.0, ssaa=12)),
    dict(target=30, psnr=33.0, low=32.0, high=34.0, pred=31.0, why="stalled", certified=False, why_not="step",
         step_psnr=41.2, best_certified=None),
    # below the target and uncertified, a certified try lower still
    dict(target=30, psnr=28.5, low=27.5, high=29.5, pred=31.0, why="tries", certified=False, why_not="step",
         step_psnr=37.0, best_certified=_try(27.0, 26.5, 27.5, ssaa=1)),
])
def test_budget_message_never_contradicts_its_figures(case):
    """'met' exactly when a try's figure reaches the target AND is certified, whatever the
    prediction said; a miss quotes the best measured figure, why it is not certified (the
    test that failed, with its numbers) and the best certified one; the figures printed are
    the info's; no branch says 'met' of a figure it calls uncertified."""
    c = dict(case)
    target, psnr, low, high, pred, why = (c.pop(k) for k in ("target", "psnr", "low", "high", "pred", "why"))
    b = _budget(target, psnr, low, high, pred, why, **c)
    msg = B.budget_message(b)
    met = b["certified"] and psnr >= target
    assert b["met"] == met
    assert (" met as measured against a certified reference" in msg) == met and ("NOT met" in msg) == (not met)
    assert f"{psnr:.2f} dB" in msg and f"{low:.1f} to {high:.1f}" in msg
    assert "no setting" not in msg and "best achievable" not in msg
    if met:
        assert ("lower bound" in msg) == (low < target) and "not certified" not in msg
        if low < target:
            assert f"lower bound {low:.1f} dB is under the target" in msg
        return
    assert "predict" not in msg                                    # a miss quotes no prediction
    assert f"the best measured (the image written) is {psnr:.2f} dB" in msg
    assert ("reaches the target but is not certified" in msg) == (psnr >= target and not b["certified"])
    bc = b["best_certified"]
    if b["certified"]:
        assert msg.count(" dB (bounds") == 1 and ", certified" in msg and "not certified" not in msg
        return
    from qjulia.validate.reference import FIGURE_TOL_DB, MARGIN_DB
    if b["why_not"] == "figure":
        assert f"still moved {abs(b['best_measured']['delta_db']):.2f} dB" in msg and f"over {FIGURE_TOL_DB:g}" in msg
    else:
        bm = b["best_measured"]
        assert f"({bm['step_psnr_db']:.1f} dB) than the figure + {MARGIN_DB:g} dB ({psnr + MARGIN_DB:.1f})" in msg
    assert f"at reference level {b['best_measured']['reference_level']}" in msg
    if bc is None:
        assert "no try's figure is certified" in msg
    else:
        assert f"the best certified is {bc['psnr_db']:.2f} dB (bounds {bc['psnr_low_db']:.1f} to " in msg
        assert f"ssaa {bc['ssaa']}," in msg.split("the best certified is")[1]


def _first_choice(monkeypatch, **setting):
    """choose_render as shipped, but its first choice replaced by setting (ssaa, pixel_eps,
    iterations), as if the probe had picked it."""
    real = B.choose_render

    def first(scene, target, model=None, max_ssaa=None):
        sc, info = real(scene, target, model=model, max_ssaa=max_ssaa)
        return sc, {**info, **setting}
    monkeypatch.setattr(B, "choose_render", first)


def test_meet_render_escalates_until_the_measured_figure_meets_the_target(monkeypatch):
    """A first choice that misses when measured (here the plain default, as if the probe had
    picked it): finer settings are rendered and measured until one meets the target; each
    try's figure is the measurement of its render. (The target is 22 dB: at 23 dB spiral at
    24x24 is not met under the two-refinement figure test: the second try, ssaa 1 at 1/32 px,
    read 23.66 dB at level 11 after moves of 0.25 then 0.26 dB, the finer ones fall 0.3-1.3 dB a
    level. At 22 dB the second try, ssaa 1 at 1/16 px, is certified at level 10 after 0.24 and
    0.22 dB.)"""
    s = small(HELD_ASIDE, 24)
    _first_choice(monkeypatch, ssaa=1, pixel_eps=0.5, iterations=12)
    res, b = B.meet_render(s, 22.0)
    psnr = [t["psnr_db"] for t in b["tries"]]
    assert len(psnr) >= 2 and psnr[0] < 22.0
    assert b["met"] and b["certified"] and b["why_stopped"] == "met" and b["psnr_db"] == psnr[-1] >= 22.0
    assert b["tries"][-1]["met"] and b["tries"][-1]["certified"]
    # stopped at the first that met it: each before was under the target or not certified
    assert all(not t["met"] and (t["psnr_db"] < 22.0 or not t["certified"]) for t in b["tries"][:-1])
    finer = [(t["ssaa"], -t["pixel_eps"], -t["step_scale"], t["iterations"]) for t in b["tries"]]
    assert all(all(x >= y for x, y in zip(b2, a2)) and b2 != a2 for a2, b2 in zip(finer, finer[1:]))
    assert res.scene.render.ssaa == b["ssaa"] and res.scene.render.pixel_eps == b["pixel_eps"]
    assert res.stats["measured_error"]["psnr_db"] == b["psnr_db"]
    # the figure is the render's: measured again here against the same references
    hit, t = A.per_pixel_hits(res.hits.hit, res.hits.t, res.scene.render.ssaa)
    from qjulia.validate.reference import measure
    last = b["tries"][-1]   # (measured against more levels when its first figure was uncertified)
    again = measure(res.image[..., :3], hit, t, res.scene, (b["ssaa"], b["pixel_eps"], b["step_scale"], b["iterations"]),
                    max_level=last["reference_level"] if last["extra_levels"] else None)
    assert again.psnr_db == pytest.approx(b["psnr_db"], abs=1e-9) and again.certified


def _fake_measurement(db, certified, level, why_not="step", step=35.0, delta=-0.3):
    from qjulia.validate.reference import Measurement
    return Measurement(db, db - 1.0, db + 1.0, delta, 0.5, None, 1.0, 0.0, certified, None if certified else why_not,
                       levels=[{"step_psnr_db": step}], reference_level=level, setting_level=0)


@pytest.mark.parametrize("cap, certify_from", [(1, 1), (1, None), (5, 3), (5, None)])
def test_an_uncertified_figure_over_the_target_is_not_met(monkeypatch, cap, certify_from):
    """"met" means certified: a try whose figure reaches the target without a certificate is
    measured again against EXTRA_LEVELS more reference levels (measure's max_level: its finest
    level + EXTRA_LEVELS), for at most EXTENDED_TRIES_MAX (cap) tries of the budget; when that
    certifies nothing it is not met and the ladder goes on, to the first try whose figure is at
    least the target AND certified, not an earlier, higher uncertified one; a try past the cap
    is judged by its own measurement (not measured further, counted in tries_capped, said in
    the message). The levels only the extension rendered are counted once in extra_de_evals.
    Where none is certified: NOT met, the best measured try's render returned and its figures
    reported as uncertified."""
    from qjulia.validate import reference as R
    monkeypatch.setattr(B, "EXTENDED_TRIES_MAX", cap)
    s = small(HELD_ASIDE, 16)
    _first_choice(monkeypatch, ssaa=1, pixel_eps=0.5, iterations=12)
    asked = []

    def fig(setting):   # rises with every finer setting, over the target of 31 from the first
        return 32.0 + setting[0] - math.log2(setting[1])

    def swept(setting):   # the default levels (up to 5): over the target, uncertified
        return _fake_measurement(fig(setting), False, 5)

    def remeasure(image, hit, t, scene, setting, *, max_level=None, **kw):
        asked.append((tuple(setting), max_level))
        ok = certify_from is not None and len(asked) >= certify_from
        m = _fake_measurement(fig(setting) - 0.5, ok, max_level if not ok else max_level - 1, "figure")
        m.levels = [{"level": k, "de_evals": 10 ** (k - 5), "step_psnr_db": 35.0} for k in range(1, m.reference_level + 1)]
        return m
    monkeypatch.setattr(R, "measure", remeasure)
    res, b = B.meet_render(s, 31.0, measured=swept, max_tries=5)
    tries = b["tries"]
    n_ext = min(cap, len(tries))
    assert [a[1] for a in asked] == [5 + B.EXTRA_LEVELS] * n_ext            # two more levels, for cap tries
    assert [t["extra_levels"] > 0 for t in tries] == [i < n_ext for i in range(len(tries))]
    assert [t["extension_capped"] for t in tries] == [i >= n_ext for i in range(len(tries))]
    assert b["tries_capped"] == len(tries) - n_ext and b["extended_tries_max"] == cap
    assert all(t["psnr_db"] >= 31.0 for t in tries)                      # every figure reached the target
    assert [t["certified"] for t in tries] == [certify_from is not None and i + 1 >= certify_from
                                               for i in range(len(tries))]
    assert [t["met"] for t in tries] == [t["certified"] for t in tries]
    top = 5 + B.EXTRA_LEVELS - (certify_from == 1)     # an extension that certifies stops a level short
    assert b["extra_reference_levels"] == list(range(6, top + 1))          # once, however many tries asked
    assert b["extra_de_evals"] == sum(10 ** (k - 5) for k in range(6, top + 1))
    msg = B.budget_message(b)
    assert f"more reference level{'s' if top > 6 else ''} for an uncertified figure ({b['extra_de_evals']:,} DE" in msg
    assert ("the cost cap" in msg) == (b["tries_capped"] > 0)
    if certify_from is not None:
        assert len(tries) == certify_from and b["met"] and b["certified"] and b["why_stopped"] == "met"
        assert b["psnr_db"] == tries[-1]["psnr_db"] and b["best_certified"] == tries[-1]
        assert "met as measured against a certified reference" in msg
    else:
        assert not b["met"] and not b["certified"] and b["best_certified"] is None and b["why_stopped"] != "met"
        bm = max(tries, key=lambda t: t["psnr_db"])
        assert b["best_measured"] == bm and b["psnr_db"] == bm["psnr_db"] and res.scene.render.ssaa == bm["ssaa"]
        assert res.stats["measured_error"]["psnr_db"] == bm["psnr_db"]
        assert "NOT met" in msg and "reaches the target but is not certified" in msg and "no try's figure" in msg
        assert f"{bm['psnr_db']:.2f} dB" in msg
        assert ("still moved 0.30 dB" if bm["extra_levels"] else "the last two references agree less") in msg
        if cap == 1:
            assert f"{len(tries) - 1} more at or above the target uncertified judged by their own measurement" in msg


def test_a_level_a_later_try_reached_is_not_extra_and_every_level_is_counted_once(monkeypatch):
    """The first try (uncertified over the target at level 5) is measured to level 5 +
    EXTRA_LEVELS; the second try's own measurement reaches those levels (certified at 7): they
    are not the rule's extra levels (extra_reference_levels empty, extra_de_evals 0), and the
    budget's reference levels are 1-7, each counted once in reference_de_evals."""
    from qjulia.validate import reference as R
    s = small(HELD_ASIDE, 16)
    _first_choice(monkeypatch, ssaa=1, pixel_eps=0.5, iterations=12)
    calls = []

    def fake(image, hit, t, scene, setting, *, max_level=None, **kw):
        calls.append(max_level)
        first = len(calls) <= 2          # the first try: its own measurement, then its extension
        level = 5 if max_level is None and first else 5 + B.EXTRA_LEVELS
        m = _fake_measurement(32.0, not first, level, "figure")
        m.levels = [{"level": k, "de_evals": 10 ** k, "step_psnr_db": 35.0} for k in range(1, level + 1)]
        return m
    monkeypatch.setattr(R, "measure", fake)
    _, b = B.meet_render(s, 31.0, max_tries=3)
    assert calls == [None, 5 + B.EXTRA_LEVELS, None] and b["met"] and len(b["tries"]) == 2
    assert b["tries"][0]["extra_levels"] == B.EXTRA_LEVELS and b["tries"][1]["extra_levels"] == 0
    assert b["extra_reference_levels"] == [] and b["extra_de_evals"] == 0
    top = 5 + B.EXTRA_LEVELS
    assert b["reference_levels"] == list(range(1, top + 1))
    assert b["reference_de_evals"] == sum(10 ** k for k in range(1, top + 1))


def test_judged_keeps_a_certified_figure_or_one_under_the_target():
    """Only an uncertified figure at or above the target is measured again (finer references
    do not raise a figure, so a miss stays a miss); the levels added are reported."""
    def never(max_level):
        raise AssertionError("measured again")
    for m in (_fake_measurement(35.0, True, 6), _fake_measurement(29.0, False, 6)):
        assert B.judged(m, 30.0, never) == (m, 0)
    m2, extra = B.judged(_fake_measurement(30.0, False, 6), 30.0, lambda k: _fake_measurement(29.6, True, k - 1))
    assert extra == B.EXTRA_LEVELS - 1 and m2.certified and not B.meets(m2, 30.0) and B.meets(m2, 29.5)
    assert not B.meets(_fake_measurement(40.0, False, 6), 30.0) and B.meets({"psnr_db": 30.0, "certified": True}, 30.0)


def test_a_miss_shifts_the_predictions_by_its_own_measurement():
    """After a try measured short, the model's predictions move by that try's measured -
    predicted, and the cheapest dearer candidate at least as fine in every setting that then
    meets the target is next (not one already tried, not a coarser one); None off the model."""
    def p(c, db, cost):
        return {"candidate": c, "predicted_psnr_db": db, "cost": cost}
    preds = {c: p(c, db, cost) for c, db, cost in (((1, 0.5, 24), 30.0, 1.0), ((1, 0.25, 24), 31.0, 1.2),
                                                     ((1, 0.125, 24), 32.0, 1.4), ((2, 0.5, 24), 33.0, 1.3),
                                                     ((2, 0.125, 24), 35.0, 5.0), ((3, 0.125, 24), 37.0, 9.0))}
    s = (1, 0.25, 1.0, 24)
    # predicted 31, measured 29: every prediction 2 dB lower; 32 needs a prediction of 34
    assert B._recalibrated(preds, s, 29.0, 32.0, [s]) == (2, 0.125, 1.0, 24)
    # (2, 0.5) is cheaper and meets it after the shift, but it is coarser in pixel_eps: (1, 0.125) is next
    assert B._recalibrated(preds, s, 29.0, 29.5, [s]) == (1, 0.125, 1.0, 24)
    assert B._recalibrated(preds, s, 29.0, 29.5, [s, (1, 0.125, 1.0, 24)]) == (2, 0.125, 1.0, 24)
    assert B._recalibrated(preds, s, 29.0, 40.0, [s]) is None                 # none predicted to meet it
    assert B._recalibrated(preds, (4, 0.25, 1.0, 24), 29.0, 32.0, []) is None  # not a model candidate
    # within a supersampling cap (the memory budget's): the cheapest that keeps to it, or none
    assert B._recalibrated(preds, s, 29.0, 32.0, [s], max_ssaa=2) == (2, 0.125, 1.0, 24)
    assert B._recalibrated(preds, s, 29.0, 32.0, [s], max_ssaa=1) is None


def test_cli_mesh_tolerance_is_measured_against_the_converged_surface(tmp_path):
    """The c = 0 ball (the set at 12 iterations is the ball of radius 16 ** (2 ** -12)):
    `mesh --tolerance` records raw + simplification = T, a measured max both ways, and says
    "met" exactly when that max is within T; the vertices' bound is at least their exact
    distance to the sphere (an upper bound) and close to it."""
    import trimesh
    stl, js = tmp_path / "b.stl", tmp_path / "b.json"
    p = _qjulia("mesh", str(EXAMPLES / "ball.toml"), "-o", str(stl), "--size-mm", "60", "--tolerance", "6",
                "--json", str(js), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    b = json.loads(js.read_text())["budget"]
    m = b["measured"]
    assert b["predicted_raw_mm"] + b["simplify_tolerance_mm"] == pytest.approx(6.0, rel=1e-12)
    assert b["met"] == (m["max_mm"] <= 6.0) and ("budget 6 mm met" in p.stdout) == b["met"]
    assert f"max {m['max_mm']:.3g} mm" in p.stdout and "NOT met" not in p.stdout if b["met"] else "NOT met" in p.stdout
    rec = json.loads(js.read_text())
    mesh = trimesh.load(stl)
    r = 16.0 ** (2.0 ** -12) * rec["scale_mm_per_unit"]
    c = np.asarray(rec["offset_mm"], float)
    exact = np.abs(np.linalg.norm(mesh.vertices - c, axis=1) - r)
    assert exact.max() - 1e-6 <= m["mesh_to_surface_max_mm"] <= exact.max() * 1.05 + 1e-3, (exact.max(), m)
    # validate quotes that measurement as the figure against the set's boundary
    p = _qjulia("validate", str(EXAMPLES / "ball.toml"), str(stl), "--views", "2", "--size", "64x64", cwd=tmp_path)
    assert p.returncode in (0, 1), p.stderr
    assert (f"against the set's boundary at 12 iterations (escape test), measured by mesh --tolerance: max "
            f"{m['max_mm']:.3g} mm") in p.stdout


def test_probed_mesh_split_adds_up_and_follows_the_probe():
    """With a probe, the coarsest resolution (a multiple of 16) whose predicted raw error (the
    probe's, scaled by the voxel, times the safety) leaves the simplifier its share; raw +
    simplification = T exactly; the level is BUDGET_LEVEL_VOXELS of that grid's voxel."""
    from qjulia.meshing.pipeline import mesh_grid
    s = Scene.from_toml(HELD_ASIDE)
    probe = {"resolution": 96, "raw_max_mm": 1.2, "seconds": 0.0}
    for tol in (1.1, 0.5, 0.2):
        sc, info = B.choose_mesh(s, tol, probe=probe)
        n = info["resolution"]
        pred = lambda k: B.PROBE_SAFETY * 1.2 * 96 / k
        room = (1 - B.PROBE_SIMPLIFY_SHARE) * tol
        assert n % 16 == 0 and pred(n) <= room < pred(n - 16)
        assert info["predicted_raw_mm"] == pytest.approx(pred(n), rel=1e-12)
        assert info["predicted_raw_mm"] + info["simplify_tolerance_mm"] == pytest.approx(tol, rel=1e-12)
        assert sc.mesh.resolution == n
        h = mesh_grid(dataclasses.replace(sc, mesh=dataclasses.replace(sc.mesh, level="auto")), n).h
        assert sc.mesh.level == pytest.approx(B.BUDGET_LEVEL_VOXELS * h, rel=1e-12)
    # a worse probe asks for a finer grid
    worse = B.choose_mesh(s, 0.5, probe={**probe, "raw_max_mm": 2.4})[1]["resolution"]
    assert worse > B.choose_mesh(s, 0.5, probe=probe)[1]["resolution"]


def test_meet_mesh_meshes_finer_until_the_measured_figure_meets_it(monkeypatch):
    """A miss as measured re-meshes at a finer grid (as if the whole measured error were the
    raw mesh's); "met" is exactly measured max <= T; the retries are bounded."""
    from types import SimpleNamespace
    from qjulia.validate import surface
    s = Scene.from_toml(HELD_ASIDE)
    made = []

    def make(sc, simp):
        made.append((sc.mesh.resolution, simp))
        return SimpleNamespace(resolution=sc.mesh.resolution)

    def fake_errors(res, julia, **kw):   # error ~ 300 / n mm
        e = 300.0 / res.resolution
        return {"max_mm": e, "surface_to_mesh_max_mm": e, "mesh_to_surface_max_mm": e / 2}

    monkeypatch.setattr(surface, "surface_errors", fake_errors)
    probe = {"resolution": 96, "raw_max_mm": 0.5, "seconds": 0.0}   # far too optimistic a probe
    chosen = B.choose_mesh(s, 1.1, probe=probe)
    res, b = B.meet_mesh(s, 1.1, make, chosen=chosen)
    assert [m[0] for m in made] == [t["resolution"] for t in b["tries"]]
    assert all(b2 > a2 for a2, b2 in zip([m[0] for m in made], [m[0] for m in made][1:]))
    assert b["met"] == (b["measured"]["max_mm"] <= 1.1) and b["met"]
    assert b["tries"][0]["max_mm"] > 1.1 and len(b["tries"]) >= 2
    # after a miss the split still adds up: predicted raw + simplification = T
    assert b["predicted_raw_mm"] + b["simplify_tolerance_mm"] == pytest.approx(1.1, rel=1e-12)
    made.clear()
    _, b = B.meet_mesh(s, 0.05, make, chosen=B.choose_mesh(s, 0.05, probe=probe), retries=1)
    assert not b["met"] and len(b["tries"]) == 2 and b["tries"][-1]["resolution"] == 4096


def test_escalation_goes_past_ssaa_8_within_its_cap():
    """The ladder's settings after the first go on to ssaa 16 (levels 6 and 7: 12 and 16 at
    a pixel footprint / 128 and / 256) when the cap allows it, and stop at the cap otherwise;
    never past MIN_PIXEL_EPS."""
    first = (2, 0.125, 24)
    full = list(B._escalation(first, 1.0, 16))
    assert max(s[0] for s in full) == 16 and (16, 1 / 256) in {(s[0], s[1]) for s in full}
    assert all(s[1] >= B.MIN_PIXEL_EPS for s in full)
    for cap in (8, 5):
        capped = list(B._escalation(first, 1.0, cap))
        assert max(s[0] for s in capped) == cap and capped[-1][1] == 1 / 256


def test_budget_ssaa_cap_follows_the_memory_budget():
    """--target-psnr's tries render in one piece: the finest supersampling is the largest whose
    estimate, twice over (the try and the best before it), fits --max-memory-gb (16 at 256x256
    in the default 8 GB, less for a larger image or a smaller budget); the budget's message
    names the cap it met."""
    from qjulia.cli.render import budget_max_ssaa, estimate_render_gb
    assert budget_max_ssaa(256, 256, 8.0) == 16
    n = budget_max_ssaa(1024, 1024, 8.0)
    assert 1 <= n < 16 and 2 * estimate_render_gb(1024, 1024, n) <= 8.0 < 2 * estimate_render_gb(1024, 1024, n + 1)
    assert budget_max_ssaa(4096, 4096, 0.5) == 0   # even ssaa 1 does not fit: the command refuses it
    b = {**_budget(40, 38.0, 37.0, 39.0, 41.0, "limit"), "max_ssaa": 12}
    assert "(ssaa 12, pixel_eps 1/256); the memory budget held the tries to ssaa 12" in B.budget_message(b)
    assert "held the tries to ssaa 12" in B.budget_message({**b, "why_stopped": "stalled"})
    assert "ssaa 16, pixel_eps 1/256)" in B.budget_message({**b, "max_ssaa": 16})
    assert "memory budget" not in B.budget_message({**b, "max_ssaa": 16})


def test_meet_render_keeps_to_its_ssaa_cap(monkeypatch):
    """Every try of a capped budget renders at no more than the cap, the first included (a
    first choice above it is rendered at the cap)."""
    s = small(HELD_ASIDE, 16)
    _first_choice(monkeypatch, ssaa=8, pixel_eps=0.0625, iterations=24)
    res, b = B.meet_render(s, 90.0, max_ssaa=3, max_tries=3)
    assert b["max_ssaa"] == 3 and all(t["ssaa"] <= 3 for t in b["tries"]) and b["tries"][0]["ssaa"] == 3
    assert res.scene.render.ssaa <= 3 and not b["met"]


def test_auto_tiles_fit_the_memory_budget():
    """Without --tile a render over the budget is tiled in tiles of 512, halved while their
    estimate is over it: ssaa 16 at 1024^2 in 8 GB takes tiles of 256 (512 would need 13.6 GB)."""
    from qjulia.cli.render import auto_tile
    from qjulia.distributed.tiles import tiled_memory_gb
    from qjulia.scene import RenderSettings
    rs = RenderSettings(width=1024, height=1024, ssaa=16)
    t = auto_tile(rs, 8.0)
    assert t == 256 and tiled_memory_gb(1024, 1024, 16, t) <= 8.0 < tiled_memory_gb(1024, 1024, 16, 2 * t)
    assert auto_tile(RenderSettings(width=1024, height=1024, ssaa=4), 8.0) == 512
    assert auto_tile(RenderSettings(width=16384, height=16384, ssaa=4), 1.0) == 512   # the image itself is over


def test_every_try_keeps_to_the_cap_the_model_and_the_ladder_alike(monkeypatch):
    """With measurements short of the target the tries follow the model's recalibrated
    candidates, then the ladder: with a cap of 1 none renders above it (without the cap the
    same tries go past it), and the first choice is the model's best at the cap."""
    from qjulia.validate.reference import Measurement
    s = small(HELD_ASIDE, 16)

    def short(setting):
        db = 15.0 + 0.5 * setting[0] - math.log2(setting[1])
        return Measurement(db, db - 1, db + 1, 0.0, 0.0, None, 1.0, 0.0, True, None)
    capped = B.meet_render(s, 60.0, max_ssaa=1, max_tries=4, measured=short)[1]
    free = B.meet_render(s, 60.0, max_tries=4, measured=short)[1]
    assert all(t["ssaa"] == 1 for t in capped["tries"]) and max(t["ssaa"] for t in free["tries"]) > 1
    _, info = B.choose_render(s, 60.0, max_ssaa=1)
    assert info["ssaa"] == 1 and capped["predicted_psnr_db"] == info["predicted_psnr_db"]


def test_budget_message_numbers_never_round_into_the_other_side():
    """A NOT-met message prints its deciding numbers with the digits that keep their order: a
    certified 39.996 dB against 40 dB is not '40.00 dB'; a reference step of 50.03 dB against a
    figure + 10 dB of 50.04 is not '50.0 ... (50.0)'; a change of 0.2549 dB is not '0.25 dB (over
    0.25)'."""
    msg = B.budget_message(_budget(40, 39.996, 39.0, 41.0, 41.0, "limit"))
    assert "NOT met" in msg and "39.996 dB" in msg and "40.00 dB" not in msg
    msg = B.budget_message(_budget(40, 40.04, 39.0, 41.0, 41.0, "limit", certified=False, why_not="step",
                                   step_psnr=50.03, best_certified=None))
    assert "(50.03 dB) than the figure + 10 dB (50.04)" in msg
    msg = B.budget_message(_budget(40, 40.04, 39.0, 41.0, 41.0, "limit", certified=False, why_not="figure",
                                   delta=-0.2549, best_certified=None))
    assert "still moved 0.255 dB" in msg and "moved 0.25 dB" not in msg
    # the figure test holds at each of the last two refinements: both moves are named, the one
    # under the tolerance too (a dip: 0.34 then 0.23), and neither prints as the tolerance
    bm = _budget(40, 40.04, 39.0, 41.0, 41.0, "limit", certified=False, why_not="figure", delta=-0.23,
                 best_certified=None)
    bm["best_measured"]["delta_prev_db"] = -0.34
    msg = B.budget_message(bm)
    assert "still moved 0.34 then 0.23 dB at the last 2 reference levels (over 0.25 at one of the last 2)" in msg
    assert B.figure_moves_text(-0.2501, 0.2499) == ("the figure still moved 0.2501 then 0.2499 dB at the last 2 "
                                                    "reference levels (over 0.25 at one of the last 2)")
    assert B.figure_moves_text(float("nan"), -0.3).startswith("the figure still moved 0.30 dB at the last reference level")
    assert B._digits(31.0, 30.0) == 2 and B._digits(30.0, 30.0) == 2 and B._digits(29.9999, 30.0) == 4


def test_a_budget_holds_two_renders_at_most(monkeypatch):
    """While a try renders, at most one earlier render is alive (the best one): budget_try_gb's
    rule. An uncertified figure over the target is measured again through a closure that had
    kept every try's render alive (three at a time: 1.5x the memory cap at the cap's ssaa)."""
    import gc
    import weakref

    from qjulia.rendering import pipeline as P
    from qjulia.validate import reference as R
    s = small(HELD_ASIDE, 16)
    _first_choice(monkeypatch, ssaa=1, pixel_eps=0.5, iterations=12)
    real, made, alive = P.render, [], []

    def counted(*a, **k):
        gc.collect()
        alive.append(sum(r() is not None for r in made))
        res = real(*a, **k)
        made.append(weakref.ref(res))
        return res
    monkeypatch.setattr(P, "render", counted)
    figs = iter([30.0, 25.0, 26.0, 24.0])   # the best is the first try: the others must go
    monkeypatch.setattr(R, "measure", lambda *a, max_level=None, **k: _fake_measurement(29.0, True, 6))
    B.meet_render(s, 31.0, measured=lambda setting: _fake_measurement(next(figs), False, 5), max_tries=4)
    assert len(alive) >= 3 and max(alive) <= 1, alive
