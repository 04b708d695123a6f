"""Errors in the user's units and error budgets.

The metrics are checked against values worked out by hand; the reference sequence must
converge (each step smaller than the one before); the budgets are checked on a scene the
shipped cost model never saw (examples/spiral.toml; the model is fitted on classic, crane
and basilica): the choice meets the budget when measured against the converged reference.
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


def test_reference_sequence_converges():
    s = small(EXAMPLES / "classic.toml", 64)
    refs, steps = A.render_reference_sequence(s)
    assert len(refs) == len(A.RENDER_REFERENCE_LEVELS) and len(steps) == len(refs) - 1
    psnr = [st["psnr_db"] for st in steps]
    depth = [st["depth_mean_px"] for st in steps]
    assert all(b > a for a, b in zip(psnr, psnr[1:])), psnr        # each step smaller than the last
    assert all(b < a for a, b in zip(depth, depth[1:])), depth
    # and the plain default render is far further from the finest than the last step is
    r = render(s)
    hit, t = A.per_pixel_hits(r.hits.hit, r.hits.t, 1)
    e = A.render_errors(r.image, hit, t, refs[-1])
    assert e["psnr_db"] < psnr[-1] - 10


def test_shipped_model_never_saw_the_held_aside_scene():
    m = B.load_model()
    trained = {k.split("@")[0] for k in m["render"]["trained_on"]}
    assert HELD_ASIDE.stem not in trained and HELD_ASIDE.stem not in m["mesh"]["trained_on"]
    assert len(m["render"]["candidates"]) == len(B.RENDER_CANDIDATES)


@pytest.mark.parametrize("target", [22.0, 27.0])
def test_render_budget_met_on_held_aside_scene(target):
    s = small(HELD_ASIDE)
    ref = A.render_reference(s, len(A.RENDER_REFERENCE_LEVELS) - 1)
    chosen, info = B.choose_render(s, target)
    assert info["met_prediction"] and info["predicted_psnr_db"] >= target
    r = render(chosen)
    hit, t = A.per_pixel_hits(r.hits.hit, r.hits.t, chosen.render.ssaa)
    e = A.render_errors(r.image, hit, t, ref)
    assert e["psnr_db"] >= target, (info, e)
    # the probe is cheap next to the job it steers
    assert info["probe_de_evals"] < 0.5 * r.stats["de_evals"]


def test_render_budget_cost_rises_with_the_target():
    s = small(HELD_ASIDE, 64)
    costs = [B.choose_render(s, t)[1]["predicted_cost"] for t in (15.0, 25.0, 35.0)]
    assert costs[0] <= costs[1] <= costs[2] and costs[0] < costs[2]


def test_budget_refuses_nonsense():
    s = small(HELD_ASIDE, 32)
    for bad in (0.0, -3.0, math.nan, math.inf):
        with pytest.raises(B.BudgetError):
            B.choose_render(s, bad)
        with pytest.raises(B.BudgetError):
            B.choose_mesh(s, bad)


def test_mesh_budget_met_on_held_aside_scene():
    """A loose tolerance (coarse grid): the printed mesh is within it of a fine mesh, in mm."""
    from qjulia.meshing.pipeline import mesh
    s = Scene.from_toml(HELD_ASIDE)
    tol = 2.0
    chosen, info = B.choose_mesh(s, tol)
    assert info["met_prediction"] and info["resolution"] <= 128
    res = mesh(chosen, max_error_mm=info["simplify_tolerance_mm"] or None)
    ref = mesh(dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=256),
                                   julia=dataclasses.replace(s.julia, iterations=24)), simplify=False)
    mm = ref.stats["scale_mm_per_unit"]
    d = A.mesh_distances(res.to_scene(res.vertices), res.faces, ref.to_scene(ref.vertices), ref.faces, mm_per_unit=mm)
    assert d["hausdorff_mm"] <= tol, (info, d)
    finer = B.choose_mesh(s, tol / 4)[1]
    assert finer["resolution"] > info["resolution"]


def _qjulia(*args, cwd):
    return subprocess.run([sys.executable, "-m", "qjulia", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_budgets(tmp_path):
    out = tmp_path / "q.png"
    p = _qjulia("render", str(HELD_ASIDE), "-o", str(out), "--size", "64x64", "--quality", "good",
                "--json", str(tmp_path / "q.json"), "--measure-error", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rec = json.loads((tmp_path / "q.json").read_text())
    assert rec["budget"]["target_psnr_db"] == B.QUALITY_DB["good"]
    assert rec["measured_error"]["psnr_db"] >= B.QUALITY_DB["good"]
    assert "budget 25 dB" in p.stdout and "measured against the converged reference" in p.stdout
    for args in (("--target-psnr", "-3"), ("--target-psnr", "nan")):
        p = _qjulia("render", str(HELD_ASIDE), "-o", str(tmp_path / "bad.png"), *args, cwd=tmp_path)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--target-psnr" in p.stderr
        assert not (tmp_path / "bad.png").exists()
    p = _qjulia("mesh", str(HELD_ASIDE), "-o", str(tmp_path / "bad.stl"), "--tolerance", "0.5", "--resolution", "64",
                cwd=tmp_path)
    assert p.returncode == 2 and "--tolerance" in p.stderr and not (tmp_path / "bad.stl").exists()
    p = _qjulia("mesh", str(HELD_ASIDE), "-o", str(tmp_path / "bad.stl"), "--tolerance", "0", cwd=tmp_path)
    assert p.returncode == 2 and "--tolerance" in p.stderr and not (tmp_path / "bad.stl").exists()


def test_point_mesh_distance_is_exact():
    """Against trimesh's closest point (rtree) on a coarse sphere, points near and far, and
    against dense sampling of single triangles (never farther than any sample)."""
    import trimesh
    from trimesh.proximity import closest_point
    m = trimesh.creation.icosphere(2)
    rng = np.random.default_rng(3)
    p = np.concatenate([rng.normal(size=(2000, 3)) * 1.4, rng.normal(size=(200, 3)) * 20])
    d = A.point_mesh_distance(p, m.vertices, m.faces, k=2)
    _, dref, _ = closest_point(m, p)
    assert np.abs(d - dref).max() < 1e-12
    a, b, c, q = (rng.normal(size=(500, 3)) for _ in range(4))
    dt = A.point_triangle_distance(q * 2, a, b, c)
    u, w = rng.random((2, 500, 300, 1))
    flip = u + w > 1
    u, w = np.where(flip, 1 - u, u), np.where(flip, 1 - w, w)
    pts = a[:, None] + u * (b - a)[:, None] + w * (c - a)[:, None]
    ds = np.linalg.norm(pts - 2 * q[:, None], axis=2).min(axis=1)
    assert (dt <= ds + 1e-12).all() and np.median(ds - dt) < 0.05
    # a degenerate triangle (a segment) is its segment
    z = np.zeros((1, 3))
    e = np.array([[1.0, 0, 0]])
    assert A.point_triangle_distance(np.array([[0.5, 2.0, 0]]), z, e, e)[0] == pytest.approx(2.0)
    d2 = A.mesh_distances(m.vertices, m.faces, m.vertices * 1.1, m.faces, mm_per_unit=10.0)
    assert d2["hausdorff_mm"] == pytest.approx(1.0, rel=1e-6)     # every vertex 0.1 units out
