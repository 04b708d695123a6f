"""Sphere tracer wrapper: packs the scene into kernel arrays and returns Hits.

``trace`` runs either the numba kernels (``backend="numba"``) or their numpy
twin (``backend="numpy"``); both implement the same policy:

* rays start where they enter the bounding ball |p| <= R of the slice (or at
  the eye when it is inside) and rays that miss the ball are never marched;
* step = step_scale * DE, capped at max_step when that is > 0;
* hit when DE <= eps, eps = eps_fixed + eps_per_t * t; NaN, +inf and DE <= 0
  are hits, never misses;
* after max_steps inside the ball the ray is EXHAUSTED and counted as a hit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import _kernels as K
from .camera import PinholeCamera
from .de import orbit
from .scene import Julia, RenderSettings

__all__ = ["Hits", "pack_julia", "trace_params", "trace", "trace_dirs", "surface_normals",
           "shadow_visibility", "BACKENDS"]

BACKENDS = ("numba", "numpy")


def pack_julia(julia: Julia, iterations: int | None = None) -> np.ndarray:
    """Packed kernel parameters P (22,) float64; see ``_kernels``."""
    origin, basis = julia.frame
    it = julia.iterations if iterations is None else iterations
    if not isinstance(it, int):
        raise ValueError("iterations must be resolved to an integer before packing")
    return np.concatenate([np.asarray(julia.c, float), origin, basis.ravel(),
                           [float(it), julia.bailout ** 2]]).astype(np.float64)


def trace_params(julia: Julia, eps_fixed: float, eps_per_t: float, step_scale: float,
                 max_step: float, max_steps: int, eye_distance: float = 0.0,
                 refine: int = 0) -> np.ndarray:
    """Packed tracer parameters T (7,) float64; see ``_kernels``.

    The tracing ball is the slice's escape ball grown by 4 * eps (eps at the
    far side of the ball): the hit region {DE <= eps} reaches beyond R(c) (for
    c = 0 it is the ball of radius ~1 + 2 eps), and a ray must start outside it.
    """
    r = julia.slice_radius
    eps_far = eps_fixed + eps_per_t * (eye_distance + r)
    return np.array([eps_fixed, eps_per_t, step_scale, max_step, max_steps, r + 4.0 * eps_far, refine],
                    dtype=np.float64)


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


def _trace_numba(eye, dirs, P, T):
    m = dirs.shape[0]
    out = (np.empty(m), np.empty(m, np.uint8), np.empty(m, np.int32), np.empty(m, np.int64))
    K.trace_rays(eye, dirs, P, T, K.coprime_stride(m), *out)
    return out


def _trace_numpy(eye, dirs, P, T):
    """Numpy twin of ``_kernels.trace_rays`` (same policy, vectorised over rays)."""
    m = dirs.shape[0]
    c, origin, basis, it, bail = P[0:4], P[4:8], P[8:20].reshape(3, 4), int(P[20]), np.sqrt(P[21])
    eps0, eps1, k, cap, max_steps, R, refine = T[0], T[1], T[2], T[3], int(T[4]), T[5], int(T[6])
    b = dirs @ eye
    cc = eye @ eye - R * R
    disc = b * b - cc
    s = np.sqrt(np.maximum(disc, 0.0))
    t1 = np.where(disc > 0, -b + s, -1.0)
    t = np.where(disc > 0, np.maximum(-b - s, 0.0), 1.0)
    out_t = np.full(m, np.inf)
    status = np.zeros(m, np.uint8)
    steps = np.zeros(m, np.int32)
    iters = np.zeros(m, np.int64)
    traced = np.flatnonzero(t <= t1)
    live = traced
    t_prev = np.full(m, -1.0)
    for _ in range(max_steps):
        if live.size == 0:
            break
        tl = t[live]
        p = eye[None, :] + tl[:, None] * dirs[live]
        de, n, _ = orbit(p, c, origin, basis, it, bail)
        steps[live] += 1
        iters[live] += n
        hit = ~(de > eps0 + eps1 * tl) | (de == np.inf)
        status[live[hit]] = K.HIT
        ref = live[hit & (t_prev[live] >= 0)]
        if refine > 0 and ref.size:
            lo, hi = t_prev[ref].copy(), t[ref].copy()
            for _ in range(refine):
                mid = 0.5 * (lo + hi)
                dm, nm, _ = orbit(eye[None, :] + mid[:, None] * dirs[ref], c, origin, basis, it, bail)
                steps[ref] += 1
                iters[ref] += nm
                out = (dm > eps0 + eps1 * mid) & (dm != np.inf)
                lo = np.where(out, mid, lo)
                hi = np.where(out, hi, mid)
            t[ref] = hi
        t_prev[live] = tl
        step = k * de
        if cap > 0:
            step = np.minimum(step, cap)
        tn = tl + step
        gone = ~hit & (tn > t1[live])
        t[live[~hit]] = tn[~hit]
        live = live[~hit & ~gone]
    status[live] = K.EXHAUSTED
    keep = status != K.MISS
    out_t[keep] = t[keep]
    return out_t, status, steps, iters


def trace_dirs(eye: np.ndarray, dirs: np.ndarray, P: np.ndarray, T: np.ndarray, *,
               backend: str = "numba", progress: Callable[[int, int], None] | None = None,
               chunk: int = 1 << 17):
    """Trace unit rays dirs (M, 3) from eye (3,). Returns (t, status, steps, iters), each (M,)."""
    eye = np.ascontiguousarray(eye, dtype=np.float64)
    dirs = np.ascontiguousarray(dirs, dtype=np.float64).reshape(-1, 3)
    fn = _trace_numba if backend == "numba" else _trace_numpy
    m = dirs.shape[0]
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
    """Unit outward normals (M, 3) at points (M, 3); zeros where undefined."""
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.zeros_like(pts)
    if pts.shape[0]:
        K.normals(pts, P, float(h), method == "central", out)
    return out


def shadow_visibility(points: np.ndarray, light_dir: np.ndarray, P: np.ndarray, R: float, *,
                      eps: float, soft: bool, softness: float = 16.0, step_scale: float = 1.0,
                      max_steps: int = 256) -> np.ndarray:
    """Visibility of a directional light in [0, 1] from points (M, 3) (already offset off the surface)."""
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    ld = np.asarray(light_dir, dtype=np.float64)
    ld = ld / np.linalg.norm(ld)
    out = np.ones(pts.shape[0])
    if pts.shape[0]:
        K.shadow_rays(pts, ld, P, float(R), float(eps), float(softness), bool(soft),
                      float(step_scale), int(max_steps), out)
    return out


def trace(camera: PinholeCamera, julia: Julia, settings: RenderSettings, *, ssaa: int = 1,
          eps_fixed: float | None = None, eps_per_t: float | None = None, backend: str = "numba",
          iterations: int | None = None, refine: int = 0, dirs: np.ndarray | None = None, progress: Callable[[int, int], None] | None = None) -> tuple[Hits, np.ndarray]:
    """Trace every (sub)pixel of camera. Returns (Hits of shape (H*ssaa, W*ssaa), P).

    eps_fixed overrides the settings' epsilon with a fixed DE level (validation);
    eps_per_t with a footprint eps = eps_per_t * t (another image's pixels).
    refine > 0 bisects each hit that many times towards DE = eps (depth to a
    fraction of a step instead of up to one step deep). dirs: camera.rays(ssaa),
    when the caller already has them.
    Normals are analytic or central differences with h = max(eps, 1e-7) / 2.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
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
    hit = status != K.MISS
    pos = np.full((t.size, 3), np.nan)
    hi = np.flatnonzero(hit)
    d2 = dirs.reshape(-1, 3)
    pos[hi] = camera.position + t[hi, None] * d2[hi]
    # escape count and orbit trap at the hit points (value maps and palettes)
    esc = np.zeros(t.size, np.int32)
    trap = np.zeros(t.size)
    if hi.size:
        if backend == "numba":
            de_, n_, tr_ = np.empty(hi.size), np.empty(hi.size, np.int64), np.empty(hi.size)
            K.de_points(np.ascontiguousarray(pos[hi]), P, de_, n_, tr_)
        else:
            _, n_, tr_ = orbit(pos[hi], P[0:4], P[4:8], P[8:20].reshape(3, 4), int(P[20]), np.sqrt(P[21]))
        esc[hi] = n_
        trap[hi] = tr_
    nrm = np.zeros((t.size, 3))
    if hi.size:
        h = 0.5 * max(float(np.median(e0 + e1 * t[hi])), 1e-7)
        n = surface_normals(pos[hi], P, method=settings.normals, h=h)
        bad = ~np.any(n != 0, axis=1)
        n[bad] = -d2[hi][bad]  # no gradient (interior start, critical point): face the eye
        nrm[hi] = n
    hits = Hits(hit=hit.reshape(shape), t=t.reshape(shape), status=status.reshape(shape),
                steps=steps.reshape(shape), iterations=iters.reshape(shape),
                escape=esc.reshape(shape), trap=trap.reshape(shape),
                position=pos.reshape(shape + (3,)), normal=nrm.reshape(shape + (3,)))
    return hits, P
