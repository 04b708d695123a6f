"""Every numba kernel against its numpy twin, and the twins' independence from numba.

The equivalence tests call the kernels and the twins in this process. The independence
test runs the twins in a subprocess where importing numba raises ImportError (a
meta-path blocker installed before qjulia is imported), so a twin that secretly
called a kernel would fail there, and compares its results with the kernels' results
computed here.
"""
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from qjulia.fractal import kernels as K
from qjulia.fractal import reference as ref
from qjulia.fractal.params import FAULT_NAN, pack_julia
from qjulia.march.camera import PinholeCamera
from qjulia.scene import Julia, RenderSettings
from qjulia.march.tracer import point_values, shadow_visibility, surface_normals, trace
from conftest import EXAMPLES, ROOT

JULIAS = {
    "classic": Julia(c=(-0.2, 0.8, 0, 0), iterations=12),
    "deep": Julia(c=(-0.213, -0.041, -0.563, -0.560), iterations=40, bailout=1e3),
    "rotated": Julia(c=(-1, 0.2, 0, 0), slice=0.2, basis=[[0.8, 0, 0, 0.6], [0, 1, 0, 0], [0, 0, 1, 0]]),
    "dust": Julia(c=(0.18, 0.88, 0.24, 0.16), iterations=10),
}


def surface_points(julia, n=48):
    """Hit points of a small trace (on the surface, where normals matter) plus random points."""
    cam = PinholeCamera.look_at((0.3, -3.0, 0.5), (0, 0, 0), (0, 0, 1), 40.0, n, n)
    hits, _ = trace(cam, julia, RenderSettings(epsilon=1e-3))
    rng = np.random.default_rng(4)
    return np.concatenate([hits.position[hits.hit], rng.uniform(-1.6, 1.6, (2000, 3)),
                           np.zeros((1, 3))])


def kernel_normals(pts, P, h, central):
    out = np.zeros_like(pts)
    K.normals(np.ascontiguousarray(pts), P, h, central, out)
    return out


@pytest.mark.parametrize("name", sorted(JULIAS))
def test_analytic_normals_match_twin(name):
    j = JULIAS[name]
    P = pack_julia(j)
    pts = surface_points(j)
    a = kernel_normals(pts, P, 0.0, False)
    b = ref.normals_analytic(pts, P)
    assert np.array_equal(np.any(a != 0, axis=1), np.any(b != 0, axis=1))
    assert np.max(np.abs(a - b)) < 1e-12
    assert np.any(a != 0, axis=1).mean() > 0.5


@pytest.mark.parametrize("name", sorted(JULIAS))
def test_escape_potential_and_central_normals_match_twin(name):
    j = JULIAS[name]
    P = pack_julia(j)
    pts = surface_points(j)
    g = np.array([K.potential_point(x, y, z, P) for x, y, z in pts[:400]])
    g2 = ref.potential(pts[:400], P)
    fin = np.isfinite(g)
    assert np.array_equal(fin, np.isfinite(g2)) and np.array_equal(g[~fin], g2[~fin])
    assert np.max(np.abs(g[fin] - g2[fin]) / np.maximum(np.abs(g[fin]), 1e-300)) < 1e-12
    a = kernel_normals(pts, P, 2e-4, True)
    b = ref.normals_central(pts, P, 2e-4)
    assert np.array_equal(np.any(a != 0, axis=1), np.any(b != 0, axis=1))
    assert np.max(np.abs(a - b)) < 1e-9


def test_potential_is_closed_form_for_c0():
    """c = 0: |q_n| = r^(2^n), so G = ln|q_n| / 2^n = ln r (up to rounding) at any n, inside
    (4 iterations, before r^(2^n) underflows) and outside (escaped)."""
    for it, r in ((4, np.array([0.5, 0.9, 0.99])), (30, np.array([1.01, 1.5, 3.0]))):
        P = pack_julia(Julia(c=(0, 0, 0, 0), iterations=it, bailout=1e3))
        pts = np.stack([r, np.zeros(3), np.zeros(3)], 1)
        for g in (ref.potential(pts, P), [K.potential_point(x, 0.0, 0.0, P) for x in r]):
            assert np.allclose(g, np.log(r), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("soft", [False, True], ids=["hard", "soft"])
@pytest.mark.parametrize("name", ["classic", "rotated", "dust"])
def test_shadow_rays_match_twin(name, soft):
    j = JULIAS[name]
    P = pack_julia(j)
    cam = PinholeCamera.look_at((0.3, -3.0, 0.5), (0, 0, 0), (0, 0, 1), 40.0, 40, 40)
    hits, _ = trace(cam, j, RenderSettings(epsilon=1e-3))
    start = hits.position[hits.hit] + hits.normal[hits.hit] * 4e-3
    light = np.array([-0.5, -1.0, 0.8]) / np.linalg.norm([-0.5, -1.0, 0.8])
    R = j.slice_radius
    out, steps = np.ones(start.shape[0]), np.zeros(start.shape[0], np.int32)
    K.shadow_rays(start, light, P, R, 1e-3, 16.0, soft, 0.9, 256, out, steps)
    tw, tw_steps = ref.shadow_rays(start, light, P, R, 1e-3, 16.0, soft, 0.9, 256, with_steps=True)
    assert np.max(np.abs(out - tw)) < 1e-9
    assert np.array_equal(steps, tw_steps) and steps.min() >= 1   # the same DE evaluations, ray by ray
    assert 0.02 < (out == 0).mean() < 0.98      # both lit and shadowed points are compared
    # a faulted slab occludes in the twin as in the kernel
    Pf = pack_julia(j, fault=(FAULT_NAN, -0.1, 0.1))
    K.shadow_rays(start, light, Pf, R, 1e-3, 16.0, soft, 0.9, 256, out, steps)
    assert np.array_equal(out, ref.shadow_rays(start, light, Pf, R, 1e-3, 16.0, soft, 0.9, 256))


def test_tracer_functions_dispatch_to_the_twins():
    """backend="numpy" in the tracer's public functions gives the kernels' results."""
    j = JULIAS["classic"]
    P = pack_julia(j)
    pts = surface_points(j, 24)
    for method in ("analytic", "central"):
        a = surface_normals(pts, P, method=method, h=1e-4)
        b = surface_normals(pts, P, method=method, h=1e-4, backend="numpy")
        assert np.max(np.abs(a - b)) < 1e-9
    light = np.array([0.2, -1.0, 0.5])
    a = shadow_visibility(pts + 0.01, light, P, j.slice_radius, eps=1e-3, soft=True)
    b = shadow_visibility(pts + 0.01, light, P, j.slice_radius, eps=1e-3, soft=True, backend="numpy")
    assert np.max(np.abs(a - b)) < 1e-9
    for x, y in zip(point_values(pts, P), point_values(pts, P, backend="numpy")):
        assert np.allclose(x, y, rtol=1e-9, atol=0)


# ----------------------------------------------------------------------------
# twin independence: the numpy backend with numba unavailable

CHILD = textwrap.dedent('''
    import sys
    class NoNumba:
        def find_spec(self, name, path=None, target=None):
            if name == "numba" or name.startswith("numba.") or name == "llvmlite" or name.startswith("llvmlite."):
                raise ImportError(f"{name} is blocked in this test")
            return None
    sys.meta_path.insert(0, NoNumba())
    sys.path.insert(0, sys.argv[1])
    import dataclasses
    import numpy as np
    from qjulia import Scene, render
    from qjulia.fractal.params import pack_julia
    from qjulia.march.tracer import point_values, shadow_visibility, surface_normals
    scene = Scene.from_toml(sys.argv[2])
    scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, width=32, height=24, ssaa=1))
    res = render(scene, backend="numpy")
    P = pack_julia(scene.julia)
    pts = np.load(sys.argv[3])
    d, n, trap = point_values(pts, P, backend="numpy")
    na = surface_normals(pts, P, method="analytic", backend="numpy")
    nc = surface_normals(pts, P, method="central", h=1e-4, backend="numpy")
    vis = shadow_visibility(pts + 0.01, np.array([0.2, -1.0, 0.5]), P, scene.julia.slice_radius, eps=1e-3,
                            soft=True, backend="numpy")
    assert not any(m == "numba" or m.startswith("numba.") for m in sys.modules), "numba was imported"
    np.savez(sys.argv[4], image=res.image, t=res.hits.t, hit=res.hits.hit, steps=res.hits.steps,
             normal=res.hits.normal, escape=res.hits.escape, d=d, n=n, trap=trap, na=na, nc=nc, vis=vis)
''')


def test_numpy_backend_runs_without_numba(tmp_path):
    """The numpy backend (render, point values, normals, shadow rays) in a process where
    numba cannot be imported gives the numba kernels' results computed here."""
    import dataclasses
    from qjulia import Scene, render
    scene_path = EXAMPLES / "classic.toml"
    scene = Scene.from_toml(scene_path)
    scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, width=32, height=24, ssaa=1))
    P = pack_julia(scene.julia)
    pts = surface_points(scene.julia, 24)[:600]
    np.save(tmp_path / "pts.npy", pts)
    out = tmp_path / "twin.npz"
    p = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), str(scene_path), str(tmp_path / "pts.npy"),
                        str(out)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    tw = np.load(out)
    res = render(scene, backend="numba")
    assert np.array_equal(tw["hit"], res.hits.hit) and np.array_equal(tw["steps"], res.hits.steps)
    assert np.array_equal(tw["escape"], res.hits.escape)
    h = res.hits.hit
    assert np.allclose(tw["t"][h], res.hits.t[h], rtol=1e-12, atol=0)
    assert np.max(np.abs(tw["normal"] - res.hits.normal)) < 1e-9
    assert np.max(np.abs(tw["image"] - res.image)) < 1e-6
    d, n, trap = point_values(pts, P)
    assert np.array_equal(tw["n"], n) and np.allclose(tw["d"], d, rtol=1e-9, atol=0)
    assert np.allclose(tw["trap"], trap, rtol=1e-9)
    assert np.max(np.abs(tw["na"] - surface_normals(pts, P, method="analytic"))) < 1e-9
    assert np.max(np.abs(tw["nc"] - surface_normals(pts, P, method="central", h=1e-4))) < 1e-9
    vis = shadow_visibility(pts + 0.01, np.array([0.2, -1.0, 0.5]), P, scene.julia.slice_radius, eps=1e-3, soft=True)
    assert np.max(np.abs(tw["vis"] - vis)) < 1e-9


def test_numba_blocker_really_blocks(tmp_path):
    """Control for the independence test: the same blocker makes an import of the kernels fail."""
    code = CHILD.split("import dataclasses")[0] + "import qjulia.fractal.kernels\n"
    p = subprocess.run([sys.executable, "-c", code, str(ROOT)], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0 and "numba is blocked" in p.stderr
