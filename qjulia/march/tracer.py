"""Sphere tracer wrapper: packs the scene into kernel arrays and returns Hits.

``trace`` runs the numba packet kernels (``backend="numba"``,
:mod:`qjulia.fractal.packets`), the scalar numba kernels they are checked
against (``backend="scalar"``, :mod:`qjulia.fractal.kernels`: one ray per
task, the readable reference and the previous kernel of the benchmarks) or
the numpy twins (``backend="numpy"``, :mod:`qjulia.fractal.reference`: rays,
point values, normals and shadow rays); all implement the same policy:

* rays start where they enter the bounding ball |p| <= R of the slice (or at
  the eye when it is inside) and rays that miss the ball are never marched;
* step = step_scale * DE, capped at max_step when that is > 0;
* hit when DE <= eps, eps = eps_fixed + eps_per_t * t; NaN, +inf and DE <= 0
  are hits, never misses;
* after max_steps inside the ball the ray is EXHAUSTED and counted as a hit.

The numba kernels are imported only when a numba backend runs, the numpy twins
only when the numpy backend does; with ``backend="numpy"`` every function here runs
its numpy twin, so the numpy backend never imports numba.

Kernels are loaded from numba's cache (or compiled, the first run) on first
use; :func:`prepare` does it ahead of a render and announces a compile on the
``qjulia.compile`` logger.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..fractal.classify import is_dust
from ..fractal.params import MISS, pack_julia, trace_params
from ..scene import Julia, RenderSettings
from .camera import PinholeCamera

__all__ = ["Hits", "trace", "trace_dirs", "surface_normals", "shadow_visibility", "hit_shadow_visibility", "point_values",
           "step_policy", "prepare", "warm_up", "BACKENDS", "DUST_STEP_SCALE"]

BACKENDS = ("numba", "scalar", "numpy")


@dataclass
class Hits:
    """Per-ray results, all arrays of shape S (the ray grid, e.g. (H, W)).

    hit: bool, the ray stopped at the surface (status HIT or EXHAUSTED).
    t: float64 distance along the unit ray from the eye; inf for misses.
    status: uint8 0 miss, 1 hit, 2 exhausted. steps: int32 DE evaluations.
    iterations: int64 Julia iterations summed over the ray's DE evaluations.
    escape: int32 iterations to escape at the hit point (the paper's value map; 0 for misses).
    trap: float64 min |q| of the hit point's orbit (0 for misses).
    position: (S, 3) float64 hit points (NaN for misses).
    normal: (S, 3) float64 unit outward normals (0 for misses).
    """
    hit: np.ndarray
    t: np.ndarray
    status: np.ndarray
    steps: np.ndarray
    iterations: np.ndarray
    escape: np.ndarray
    trap: np.ndarray
    position: np.ndarray
    normal: np.ndarray

    @property
    def de_evals(self) -> int:
        return int(self.steps.sum())

    @property
    def julia_iterations(self) -> int:
        return int(self.iterations.sum())


#: step scale for dust c. Measured on four dust scenes at 128^2 against step 0.25:
#: 0.5 left pixels up to 19 px behind (thin pieces stepped over), 0.4 at most
#: 0.6 px, at 62 % of the reference's DE evaluations.
DUST_STEP_SCALE = 0.4


def step_policy(julia: Julia, settings: RenderSettings) -> tuple[RenderSettings, bool]:
    """(settings with a safe step scale, dust): the DE of a disconnected set oversteps,
    so dust c is marched with at most DUST_STEP_SCALE."""
    dust = is_dust(julia.c)
    if dust and settings.step_scale > DUST_STEP_SCALE:
        settings = dataclasses.replace(settings, step_scale=DUST_STEP_SCALE)
    return settings, dust


def _trace_packets(eye, dirs, P, T, progress=None):
    """One call of the packet kernel for all rays; progress(rays done, M) after its tasks."""
    from ..fractal import packets
    m = dirs.shape[0]
    out = _trace_outputs(m)
    tell = None if progress is None else (lambda k, nt: progress(m * k // nt, m))
    packets.trace_rays(eye, dirs, P, T, *out, progress=tell)
    return out


def _trace_scalar(eye, dirs, P, T):
    from ..fractal import kernels as K
    m = dirs.shape[0]
    out = _trace_outputs(m)
    K.trace_rays(eye, dirs, P, T, K.coprime_stride(m), *out)
    return out


def _trace_outputs(m: int):
    return np.empty(m), np.empty(m, np.uint8), np.empty(m, np.int32), np.empty(m, np.int64)


def _trace_numpy(eye, dirs, P, T):
    from ..fractal import reference as ref
    return ref.trace_rays(eye, dirs, P, T)


_TRACERS = {"numba": _trace_packets, "scalar": _trace_scalar, "numpy": _trace_numpy}


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def trace_dirs(eye: np.ndarray, dirs: np.ndarray, P: np.ndarray, T: np.ndarray, *,
               backend: str = "numba", progress: Callable[[int, int], None] | None = None,
               chunk: int = 1 << 17):
    """Trace unit rays dirs (M, 3) from eye (3,). Returns (t, status, steps, iters), each (M,).

    Consecutive rays should be neighbours (image rows, as camera.rays gives them):
    the packet kernel traces them side by side, in one call whose tasks report progress;
    the other backends in chunks of `chunk` rays."""
    _check_backend(backend)
    eye = np.ascontiguousarray(eye, dtype=np.float64)
    dirs = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    fn = _TRACERS[backend]
    m = dirs.shape[0]
    if backend == "numba":   # one call: its tasks are the progress steps (and where Ctrl-C is answered)
        res = fn(eye, dirs, P, T, progress)
        if progress is not None:
            progress(m, m)
        return res
    if m <= chunk:
        res = fn(eye, dirs, P, T)
        if progress is not None:
            progress(m, m)
        return res
    # chunks: a progress bar, and Ctrl-C is answered within one chunk of compiled code
    parts = []
    for a in range(0, m, chunk):
        parts.append(fn(eye, dirs[a:a + chunk], P, T))
        if progress is not None:
            progress(min(a + chunk, m), m)
    return tuple(np.concatenate(x) for x in zip(*parts))


def surface_normals(points: np.ndarray, P: np.ndarray, *, method: str = "analytic",
                    h: float = 1e-4, backend: str = "numba") -> np.ndarray:
    """Unit outward normals (M, 3) float64 at points (M, 3) float64; zeros where undefined.

    method "analytic": the gradient of |q_n| through the orbit's Jacobian;
    "central": central differences with step h (scene units) of the escape
    potential. backend "numba" runs the packet kernels, "scalar" the scalar ones,
    "numpy" the twins.
    """
    _check_backend(backend)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if backend == "numpy":
        from ..fractal import reference as ref
        return ref.normals(pts, P, float(h), method == "central")
    out = np.zeros_like(pts)
    if not pts.shape[0]:
        return out
    if backend == "scalar":
        from ..fractal import kernels as K
        K.normals(pts, P, float(h), method == "central", out)
        return out
    from ..fractal import packets
    if method != "central":
        packets.normals_analytic(pts, P, out)
        return out
    g = np.empty((6, pts.shape[0]))
    packets.potentials(pts, float(h), P, g)
    d = g[0::2] - g[1::2]                             # (3, M): G(p + h e_k) - G(p - h e_k)
    nn = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    ok = (nn > 0.0) & (nn < np.inf)
    out[ok] = (d[:, ok] / nn[ok]).T
    return out


def point_values(points: np.ndarray, P: np.ndarray, *, backend: str = "numba"):
    """(de (M,) float64, escape iterations (M,) int64, orbit trap min |q| (M,) float64)
    at points (M, 3) float64 scene units."""
    _check_backend(backend)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if backend == "numpy":
        from ..fractal import reference as ref
        return ref.de_points(pts, P)
    if backend == "numba":
        from ..fractal import packets as K
    else:
        from ..fractal import kernels as K
    m = pts.shape[0]
    de, n, trap = np.empty(m), np.empty(m, np.int64), np.empty(m)
    if m:
        K.de_points(pts, P, de, n, trap)
    return de, n, trap


def shadow_visibility(points: np.ndarray, light_dir: np.ndarray, P: np.ndarray, R: float, *,
                      eps: float, soft: bool, softness: float = 16.0, step_scale: float = 1.0,
                      max_steps: int = 256, backend: str = "numba", with_steps: bool = False):
    """Visibility (M,) float64 in [0, 1] of a directional light from points (M, 3) (already
    offset off the surface); R is the tracing ball's radius. A DE not > eps (NaN and +inf
    included) occludes. backend "numba" runs the packet kernel, "scalar" the scalar one,
    "numpy" the twin. with_steps: (visibility, each ray's DE evaluations (M,) int32)."""
    _check_backend(backend)
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    ld = _unit(light_dir)
    if backend == "numpy":
        from ..fractal import reference as ref
        return ref.shadow_rays(pts, ld, P, float(R), float(eps), float(softness), bool(soft),
                               float(step_scale), int(max_steps), with_steps=with_steps)
    if backend == "numba":
        from ..fractal import packets as K
    else:
        from ..fractal import kernels as K
    out = np.ones(pts.shape[0])
    steps = np.zeros(pts.shape[0], np.int32)
    if pts.shape[0]:
        K.shadow_rays(pts, ld, P, float(R), float(eps), float(softness), bool(soft),
                      float(step_scale), int(max_steps), out, steps)
    return (out, steps) if with_steps else out


def hit_shadow_visibility(points: np.ndarray, normals: np.ndarray, at: np.ndarray, light_dirs, P: np.ndarray,
                          R: float, *, offset: float, eps: float, soft: bool, softness: float = 16.0,
                          step_scale: float = 1.0, max_steps: int = 256, backend: str = "numba",
                          with_steps: bool = False):
    """Visibility (L, M) float64 in [0, 1] of each of L directional lights light_dirs (L, 3)
    (normalised as :func:`shadow_visibility` normalises them) from the M surface points at
    rows at (M,) int64 of points (S, 3) float64, each first moved off the surface along its
    unit normal (rows of normals (S, 3) float64) to p + n * offset (scene units). Where the
    light does not reach the face, n . l <= 0 ((n0 l0 + n1 l1) + n2 l2, each product and sum
    rounded), no ray is marched and the visibility is 1 (the shading multiplies it by zero
    there). backend "numba": all lights in one packet kernel call
    (:func:`qjulia.fractal.packets.hit_shadows`); otherwise its twin: numpy's p + n * offset,
    then :func:`shadow_visibility` of that backend per light at the rows whose face it
    reaches. The two agree bit for bit where their shadow kernels do. with_steps:
    (visibility, the DE evaluations of all its shadow rays, an int)."""
    _check_backend(backend)
    at = np.ascontiguousarray(at, dtype=np.int64)
    lights = np.array([_unit(d) for d in light_dirs], np.float64).reshape(-1, 3)
    pts = np.ascontiguousarray(points, np.float64).reshape(-1, 3)
    nrm = np.ascontiguousarray(normals, np.float64).reshape(-1, 3)
    if nrm.shape != pts.shape:
        raise ValueError(f"normals: expected {pts.shape[0]} rows as points, got {nrm.shape[0]}")
    if at.size and (int(at.min()) < 0 or int(at.max()) >= pts.shape[0]):   # the kernel reads at[] unchecked
        raise IndexError(f"at: rows must lie in [0, {pts.shape[0]}), got {int(at.min())}..{int(at.max())}")
    if backend == "numba":
        from ..fractal import packets
        out = np.empty((lights.shape[0], at.size))
        steps = np.empty((lights.shape[0], at.size), np.int32)
        packets.hit_shadows(pts, nrm, at, lights, float(offset), P, float(R), float(eps), float(softness), bool(soft),
                            float(step_scale), float(int(max_steps)), out, steps)
        return (out, int(steps.sum(dtype=np.int64))) if with_steps else out
    n = np.take(nrm, at, axis=0)
    start = np.take(pts, at, axis=0) + n * float(offset)
    out = np.ones((lights.shape[0], at.size))
    total = 0
    for k, (d, l) in enumerate(zip(light_dirs, lights)):
        ndl = n[:, 0] * l[0]
        ndl += n[:, 1] * l[1]
        ndl += n[:, 2] * l[2]
        lit = np.flatnonzero(ndl > 0)
        if lit.size:
            out[k, lit], st = shadow_visibility(start[lit], d, P, R, eps=eps, soft=soft, softness=softness,
                                                step_scale=step_scale, max_steps=max_steps, backend=backend,
                                                with_steps=True)
            total += int(st.sum(dtype=np.int64))
    return (out, total) if with_steps else out


def _unit(v) -> np.ndarray:
    """v / |v| (float64), as :func:`shadow_visibility` normalises a light direction."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def trace(camera: PinholeCamera, julia: Julia, settings: RenderSettings, *, ssaa: int = 1,
          eps_fixed: float | None = None, eps_per_t: float | None = None, backend: str = "numba",
          iterations: int | None = None, refine: int = 0, dirs: np.ndarray | None = None, progress: Callable[[int, int], None] | None = None,
          normal_h: float | None = None) -> tuple[Hits, np.ndarray]:
    """Trace every (sub)pixel of camera. Returns (Hits of shape (H*ssaa, W*ssaa), P).

    eps_fixed overrides the settings' epsilon with a fixed DE level (validation);
    eps_per_t with a footprint eps = eps_per_t * t (another image's pixels).
    refine > 0 bisects each hit that many times towards DE = eps (depth to a
    fraction of a step instead of up to one step deep). dirs: camera.rays(ssaa),
    when the caller already has them.
    Normals are analytic or central differences with h = max(eps, 1e-7) / 2, eps the median
    hit threshold of the hits (normal_h: h given, e.g. the whole image's for a tile).
    """
    _check_backend(backend)
    P = pack_julia(julia, iterations)
    if eps_per_t is not None:
        e0, e1 = 0.0, float(eps_per_t)
    elif eps_fixed is not None:
        e0, e1 = float(eps_fixed), 0.0
    elif settings.epsilon == "pixel":
        e0, e1 = 0.0, settings.pixel_eps * camera.pixel_angle / ssaa
    else:
        e0, e1 = float(settings.epsilon), 0.0
    T = trace_params(julia, e0, e1, settings.step_scale, settings.max_step, settings.max_steps,
                     eye_distance=float(np.linalg.norm(camera.position)), refine=refine)
    if dirs is None:
        dirs = camera.rays(ssaa)
    shape = dirs.shape[:2]
    t, status, steps, iters = trace_dirs(camera.position, dirs, P, T, backend=backend, progress=progress)
    hit = status != MISS
    d2 = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    if backend == "numba" and settings.normals != "central":
        # hit points, normals, escape counts and traps in one packet pass (the code below, fused)
        from ..fractal import packets
        m = t.size
        pos, nrm, esc, trap = np.empty((m, 3)), np.empty((m, 3)), np.empty(m, np.int32), np.empty(m)
        packets.hit_surface(pos, d2, status, P, nrm, esc, trap, eye=camera.position, t=t)
    else:
        pos, nrm, esc, trap = _surface(camera.position, d2, t, hit, P, settings, e0, e1, normal_h, backend)
    hits = Hits(hit=hit.reshape(shape), t=t.reshape(shape), status=status.reshape(shape),
                steps=steps.reshape(shape), iterations=iters.reshape(shape),
                escape=esc.reshape(shape), trap=trap.reshape(shape),
                position=pos.reshape(shape + (3,)), normal=nrm.reshape(shape + (3,)))
    return hits, P


def _surface(eye, d2, t, hit, P, settings, e0, e1, normal_h, backend):
    """(hit points (M, 3) NaN at misses, unit normals (M, 3) 0 at misses, escape counts (M,)
    int32, orbit traps (M,)) of the M rays d2 from eye with trace results t, hit: the twin of
    the packet kernel :func:`qjulia.fractal.packets.hit_surface` (and the central-difference
    normals, which it does not compute)."""
    pos = np.full((t.size, 3), np.nan)
    hi = np.flatnonzero(hit)
    pos[hi] = eye + t[hi, None] * d2[hi]
    # escape count and orbit trap at the hit points (value maps and palettes)
    esc = np.zeros(t.size, np.int32)
    trap = np.zeros(t.size)
    if hi.size:
        _, n_, tr_ = point_values(pos[hi], P, backend=backend)
        esc[hi] = n_
        trap[hi] = tr_
    nrm = np.zeros((t.size, 3))
    if hi.size:
        h = 0.5 * max(float(np.median(e0 + e1 * t[hi])), 1e-7) if normal_h is None else float(normal_h)
        n = surface_normals(pos[hi], P, method=settings.normals, h=h, backend=backend)
        bad = ~np.any(n != 0, axis=1)
        n[bad] = -d2[hi][bad]  # no gradient (interior start, critical point): face the eye
        nrm[hi] = n
    return pos, nrm, esc, trap


def prepare(julia: Julia, settings: RenderSettings, *, backend: str = "numba") -> float:
    """Load (or, the first run, compile) the kernels a render of this fractal with these
    settings calls, before it is timed; a compile is announced on the ``qjulia.compile``
    logger. Returns the seconds spent (about 0 once loaded). No rays are traced."""
    _check_backend(backend)
    if backend != "numba":
        return 0.0
    from ..fractal import packets
    kinds = ["trace", "normals"] if settings.normals != "central" else ["trace", "points", "potentials"]
    # ao "de" samples: on the normals kernel (packets.surface_values), or the points kernel
    if settings.mode == "shaded" and settings.shadows != "none":
        kinds.append("shadow")
    return packets.ensure_compiled(kinds)


def warm_up(backend: str = "numba") -> None:
    """Load or compile every render kernel of the backend (benchmark
    tools call this so compile time stays out of their figures)."""
    _check_backend(backend)
    if backend == "numpy":
        return
    from ..fractal import packets
    from ..scene import Scene
    s = Scene()
    if backend == "numba":
        packets.ensure_compiled(("trace", "points", "normals", "potentials", "shadow"))
        return
    cam = PinholeCamera.from_spec(s.camera, 2, 2)
    hits, P = trace(cam, s.julia, s.render, backend=backend)
    shadow_visibility(np.zeros((1, 3)) + 2.0, np.ones(3), P, 2.0, eps=1e-3, soft=True, backend=backend)
    surface_normals(np.ones((1, 3)), P, method="central", h=1e-3, backend=backend)
