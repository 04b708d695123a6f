"""Numerical stability on hard cases (issue #6): each case is a named test with its
expected behaviour in the docstring."""
import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from qjulia import Scene
from qjulia.fractal import kernels as K
from qjulia.march.camera import PinholeCamera
from qjulia.fractal.classify import is_dust
from qjulia.meshing.pipeline import mesh
from qjulia.meshing.repair import check_mesh
from qjulia.scene import Julia, MeshSettings, PrintSettings, RenderSettings
from qjulia.fractal.params import pack_julia
from qjulia.march.tracer import trace
from conftest import EXAMPLES, ROOT
from oracles.solid import assert_closed_solid


def kde(julia, pts, iterations=None):
    pts = np.ascontiguousarray(pts, np.float64)
    d = np.empty(len(pts)); n = np.empty(len(pts), np.int64); t = np.empty(len(pts))
    K.de_points(pts, pack_julia(julia, iterations), d, n, t)
    return d, n


def test_oracle_c_minus_2_segment():
    """c = -2: the set is the segment [-2, 2] of the real axis; near it DE / true distance
    lies in [0.5, 1.01] with a large bailout."""
    j = Julia(c=(-2.0, 0, 0, 0), iterations=400, bailout=1e8)
    rng = np.random.default_rng(5)
    x = rng.uniform(-1.8, 1.8, 4000)
    dist = 10 ** rng.uniform(-3, -1.3, 4000)
    ang = rng.uniform(0, 2 * np.pi, 4000)
    pts = np.stack([x, dist * np.cos(ang), dist * np.sin(ang)], axis=1)
    d, _ = kde(j, pts)
    ratio = d / dist
    assert ratio.min() >= 0.5 and ratio.max() <= 1.01, (ratio.min(), ratio.max())


def test_critical_point_orbit_is_finite_and_tracer_neither_stalls_nor_jumps():
    """Points whose orbit hits q = 0 (running derivative 0): the kernel returns a finite DE;
    a ray through the critical point of a dust set stops within a few pixels of a
    reference traced with quarter steps."""
    for c in [(-0.291, -0.399, 0.339, 0.437), (0.18, 0.88, 0.24, 0.16), (-0.2, 0.8, 0, 0)]:
        j = Julia(c=c, iterations=40, bailout=1e3)
        d, _ = kde(j, np.array([[0.0, 0.0, 0.0], [1e-200, 0, 0], [0, 1e-9, 0]]))
        assert np.all(np.isfinite(d)) and np.all(d >= 0)
    j = Julia(c=(-0.291, -0.399, 0.339, 0.437), iterations=20, bailout=1e3)
    cam = PinholeCamera.look_at((0, -3.0, 0.0), (0, 0, 0), (0, 0, 1), 30.0, 33, 33)
    h, _ = trace(cam, j, RenderSettings(step_scale=0.5, max_steps=5000))
    ref, _ = trace(cam, j, RenderSettings(step_scale=0.25, max_steps=20000))
    assert (h.status == 2).sum() == 0 and not np.isnan(h.t[h.hit]).any()
    both = h.hit & ref.hit
    behind = (h.t[both] - ref.t[both]) / (ref.t[both] * cam.pixel_angle)
    assert behind.max() <= 2.0


@pytest.mark.parametrize("c,it", [((-0.291, -0.399, 0.339, 0.437), 12), ((0.18, 0.88, 0.24, 0.16), 10),
                                  ((0.18, 0.88, 0.24, 0.16), 16)])
def test_dust_render_safe_steps(c, it):
    """Dust c (the DE oversteps): the default render policy lands no pixel more than 2 px
    behind a reference made with step scale 0.25 (step 0.5 left pixels 19 px behind)."""
    from qjulia.rendering.pipeline import render
    s = Scene.from_toml(EXAMPLES / "dust.toml")
    eye = Scene.from_dict({"camera": {"position": [0.3, -3.4, 0.8]}}).camera   # the view it was measured in
    s = dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=c, iterations=it), camera=eye,
                            render=RenderSettings(width=128, height=128, shadows="none", max_steps=40000))
    assert is_dust(c)
    res = render(s)
    ref = render(dataclasses.replace(s, render=dataclasses.replace(s.render, step_scale=0.25)))
    cam = PinholeCamera.from_spec(s.camera, 128, 128)
    a, b = res.hits, ref.hits
    both = a.hit & b.hit
    behind = (a.t[both] - b.t[both]) / (b.t[both] * cam.pixel_angle)
    assert behind.max() <= 2.0, behind.max()
    assert (a.hit & ~b.hit).sum() <= 2      # no phantom surface in front of the reference


def test_dust_mesh_warns_and_counts_pieces():
    """Dust meshing: a warning naming the set as dust and the number of pieces; bounded memory."""
    s = Scene(julia=Julia(c=(-0.291, -0.399, 0.339, 0.437), iterations=12), mesh=MeshSettings(resolution=64))
    res = mesh(s, simplify=False)
    assert res.stats["dust"] and any("dust" in w and "pieces" in w for w in res.warnings)
    assert res.stats["peak_rss_mb"] < 4000
    assert_closed_solid(res.vertices, res.faces)


def test_thin_shells_stay_watertight_and_min_thickness_makes_them_printable():
    """c = (-0.2, 0.8, 0, 0) at 128 iterations: nested shells thinner than a voxel, which the
    half-voxel level makes 4-6 mm walls at 80 mm and resolution 80. The mesh is watertight;
    with min_thickness_mm = 6 the walls thinner than 6 mm are thickened to it (the share of
    the surface under 6 mm drops below 0.1 %) and the result is still one closed solid."""
    base = Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=128), mesh=MeshSettings(resolution=80))
    res = mesh(base, simplify=False)
    assert_closed_solid(res.vertices, res.faces)
    thick = dataclasses.replace(base, print=PrintSettings(size_mm=80.0, min_thickness_mm=6.0))
    rt = mesh(thick, simplify=False)
    assert rt.level == res.level                       # the level no longer moves
    assert_closed_solid(rt.vertices, rt.faces)
    before = res.stats["thickness"]["p5_mm"]
    assert before < 6.0 and rt.stats["thicken"]["thickened"]
    t = rt.stats["thickness"]
    assert t["below_limit"] < 1e-3 and t["p1_mm"] >= 0.95 * 6.0


def test_high_iterations_bailout_1e6_no_overflow():
    """1000 iterations, bailout 1e6: the running derivative never overflows to inf/NaN
    (|q'|^2 is tracked and capped at 1e300, where the DE is 0 to double precision)."""
    j = Julia(c=(-0.2, 0.8, 0, 0), iterations=1000, bailout=1e6)
    cam = PinholeCamera.look_at((0, -3.2, 0.4), (0, 0, 0), (0, 0, 1), 40, 32, 32)
    h, _ = trace(cam, j, RenderSettings(epsilon=1e-3))
    assert not np.isnan(h.t[h.hit]).any() and not np.isnan(h.normal).any()
    assert np.all(np.isfinite(h.normal))


def test_samples_exactly_at_the_level_are_nudged():
    """Grid samples exactly at the level are pushed off it: the mesh has no degenerate faces
    and stays watertight after a real float32 STL round trip."""
    import trimesh
    from qjulia.meshing.export import encode_mesh
    j = Julia(c=(0, 0, 0, 0), iterations=12)
    n = 40
    from qjulia.meshing.sampling import Grid, sample_dense
    from qjulia.meshing.extract import mesh_dense
    g = Grid.cube(1.2, n)
    # choose the level so a whole ring of samples sits exactly on it
    p = g.lo + np.array([n // 2 + 17, n // 2, n // 2]) * g.h
    level = float(kde(j, p[None])[0][0])
    assert level > 0
    vals = sample_dense(g, pack_julia(j), level)
    assert np.abs(vals).min() > 0
    v, f = mesh_dense(vals)
    chk = check_mesh(v, f)
    assert chk.ok and chk.degenerate_faces == 0
    import io
    m = trimesh.load(io.BytesIO(encode_mesh(".stl", v * g.h, f)), file_type="stl")
    assert m.is_watertight and len(m.faces) == len(f)


@pytest.mark.parametrize("dense", [False, True], ids=["sparse", "dense"])
def test_surface_touching_the_bounds_is_capped(dense):
    """Bounds that cut the set: the outer sample layer is outside, so the mesh closes there
    (the sparse path's packet kernels and the dense path's scalar ones)."""
    s = Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=10), mesh=MeshSettings(resolution=64, bounds=0.7))
    res = mesh(s, simplify=False, dense=dense)
    assert_closed_solid(res.vertices, res.faces)
    ext = np.ptp(res.to_scene(res.vertices), axis=0)
    assert ext.max() > 1.3  # reaches the cap at +-0.7


def test_no_surface_in_bounds_is_an_error():
    from qjulia.meshing.repair import MeshError
    s = Scene(julia=Julia(c=(-0.2, 0.8, 0, 0)), mesh=MeshSettings(resolution=32, bounds=0.05))
    with pytest.raises(MeshError, match="no surface in bounds"):
        mesh(s)


def _run_cli(args, threads, cwd):
    env = {**os.environ, "NUMBA_NUM_THREADS": str(threads)}
    return subprocess.run([sys.executable, "-m", "qjulia.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, check=True)


def test_determinism_across_runs_and_thread_counts(tmp_path):
    """The same scene gives byte-identical PNG and STL with 1 and 2 threads."""
    scene = str(EXAMPLES / "crane.toml")
    outs = []
    for th in (1, 2, 2):
        png = tmp_path / f"r{th}{len(outs)}.png"
        stl = tmp_path / f"m{th}{len(outs)}.stl"
        _run_cli(["render", scene, "-o", str(png), "--size", "48x40"], th, ROOT)
        _run_cli(["mesh", scene, "-o", str(stl), "--resolution", "48", "--target-faces", "4000"], th, ROOT)
        outs.append((png.read_bytes(), stl.read_bytes()))
    assert outs[0] == outs[1] == outs[2]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(re=st.floats(-1.0, 0.25), im=st.floats(0.0, 0.7), k=st.floats(0.0, 0.5), sl=st.floats(-0.3, 0.3),
       az=st.floats(0, 2 * math.pi), el=st.floats(-1.2, 1.2), dist=st.floats(1.0, 5.0))
def test_property_no_nan_in_any_buffer(re, im, k, sl, az, el, dist):
    """Random connected c, slices and cameras (eye inside the ball included): no NaN in t of
    hits, normals, trap or escape."""
    c = (re, im, k, 0.0)
    if is_dust(c):
        c = (re * 0.3, im * 0.3, k * 0.3, 0.0)
    j = Julia(c=c, slice=sl * 0.5, iterations=12)
    eye = dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    cam = PinholeCamera.look_at(eye, (0.01, 0.02, 0.03), (0, 0, 1) if abs(math.sin(el)) < 0.95 else (0, 1, 0),
                                50, 16, 12)
    h, _ = trace(cam, j, RenderSettings(max_steps=2000))
    assert not np.isnan(h.t[h.hit]).any()
    assert not np.isnan(h.normal).any() and not np.isnan(h.trap).any()
    assert np.all(np.linalg.norm(h.normal[h.hit], axis=1) > 0.99)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(re=st.floats(-1.0, 0.2), im=st.floats(0.0, 0.8), n=st.integers(16, 40), it=st.integers(3, 14))
def test_property_small_meshes_are_watertight(re, im, n, it):
    """Random small meshing jobs are always closed, consistently wound, positive volume."""
    from qjulia.meshing.repair import MeshError
    s = Scene(julia=Julia(c=(re, im, 0.0, 0.0), iterations=it), mesh=MeshSettings(resolution=n, keep="all",
                                                                                   min_component_faces=0))
    try:
        res = mesh(s, simplify=False)
    except MeshError as e:
        assert "no surface" in str(e)
        return
    assert_closed_solid(res.vertices, res.faces)


def test_real_sigint_during_render_keeps_the_previous_file(tmp_path):
    """A real SIGINT in the middle of a render: exit 130, the previous file intact, no temp file."""
    import signal
    import time as _t
    out = tmp_path / "keep.png"
    out.write_bytes(b"precious")
    p = subprocess.Popen([sys.executable, "-m", "qjulia.cli", "render", str(EXAMPLES / "classic.toml"), "-o",
                          str(out), "--size", "2048x2048", "--ssaa", "2"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # SIGINT back to the default in the child: a parent started in the background ignores it
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _t.sleep(6.0)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert out.read_bytes() == b"precious"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["keep.png"]
