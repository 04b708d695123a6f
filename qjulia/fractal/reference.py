"""Numpy twins of the numba kernels: the same operations in the same order, vectorised
over points or rays, so the two agree to rounding. This module never imports numba
(the twin-independence test runs it with numba blocked).

Field convention: ``de(p) >= 0`` everywhere; 0 for points whose orbit never
escapes (the filled Julia set) and for points whose running derivative leaves
the float64 range (their DE is 0 to machine precision). The signed mesh field
is ``f = de - level`` with the interior (de = 0) negative.
"""
from __future__ import annotations

import numpy as np

from ..scene import Julia
from .params import DR2_LIMIT, EXHAUSTED, HIT, MISS, fault_of, unpack_julia

__all__ = ["orbit", "de", "de_points", "trace_rays", "normals_analytic", "potential", "normals_central",
           "normals", "shadow_rays"]


def orbit(points: np.ndarray, c, origin, basis, iterations: int, bailout: float,
          fault: tuple[int, float, float] = (0, 0.0, 0.0)):
    """Iterate q <- q^2 + c from the slice points.

    points: (..., 3) float64 scene coordinates. Returns (de, n, trap):
    de (...) float64 >= 0, n (...) int64 iterations done, trap (...) float64
    the minimum |q| along the orbit (orbit trap at the origin). fault: the test
    injection of :func:`qjulia.fractal.params.pack_julia` (mode, x_lo, x_hi).
    """
    p = np.asarray(points, dtype=np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 3)
    o = np.asarray(origin, dtype=np.float64)
    b = np.asarray(basis, dtype=np.float64)
    q = [o[k] + p[:, 0] * b[0, k] + p[:, 1] * b[1, k] + p[:, 2] * b[2, k] for k in range(4)]
    q0, q1, q2, q3 = (np.array(v) for v in q)
    c0, c1, c2, c3 = (float(x) for x in c)
    bail2 = float(bailout) ** 2
    a = q0 * q0
    b = q1 * q1 + (q2 * q2 + q3 * q3)
    r2 = a + b
    dr2 = np.ones_like(r2)
    trap = r2.copy()
    n = np.zeros(r2.shape, dtype=np.int64)
    live = np.ones(r2.shape, dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(int(iterations)):
            live &= r2 <= bail2
            idx = np.flatnonzero(live)
            if idx.size == 0:
                break
            a0, a1, a2, a3 = q0[idx], q1[idx], q2[idx], q3[idx]
            d = 4.0 * r2[idx] * dr2[idx]
            t = 2.0 * a0
            n0 = (a[idx] + c0) - b[idx]
            n1 = t * a1 + c1
            n2 = t * a2 + c2
            n3 = t * a3 + c3
            na = n0 * n0
            nb = n1 * n1 + (n2 * n2 + n3 * n3)
            nr = na + nb
            q0[idx], q1[idx], q2[idx], q3[idx], a[idx], b[idx], r2[idx], dr2[idx] = n0, n1, n2, n3, na, nb, nr, d
            trap[idx] = np.minimum(trap[idx], nr)
            n[idx] += 1
            live[idx] = d <= DR2_LIMIT
        escaped = (r2 > bail2) & (dr2 <= DR2_LIMIT)
        r = np.sqrt(r2)
        out = np.zeros(r2.shape)
        e = escaped
        with np.errstate(divide="ignore", invalid="ignore"):   # dr2 = 0 (the critical point): handled below
            out[e] = 0.5 * r[e] * np.log(r[e]) / np.sqrt(dr2[e])
        out[~np.isfinite(out)] = 0.0
    if fault[0]:
        inj = (p[:, 0] >= fault[1]) & (p[:, 0] <= fault[2])
        out[inj] = np.nan if fault[0] == 1 else np.inf
    return out.reshape(shape), n.reshape(shape), np.sqrt(trap).reshape(shape)


def de(points: np.ndarray, julia: Julia, iterations: int | None = None) -> np.ndarray:
    """DE of the scene's Julia set at (..., 3) float64 points; (...) float64 >= 0."""
    origin, basis = julia.frame
    it = julia.iterations if iterations is None else iterations
    return orbit(points, julia.c, origin, basis, it, julia.bailout)[0]


def de_points(pts: np.ndarray, P: np.ndarray):
    """Twin of :func:`qjulia.fractal.kernels.de_points`: (de, n, trap) at (M, 3) points for packed P."""
    c, origin, basis, it, bail = unpack_julia(P)
    return orbit(pts, c, origin, basis, it, bail, fault_of(P))


def trace_rays(eye, dirs, P, T):
    """Numpy twin of :func:`qjulia.fractal.kernels.trace_rays`: the same policy, vectorised
    over rays. eye (3,), dirs (M, 3) unit float64. Returns (t (M,) float64, inf for misses;
    status (M,) uint8; steps (M,) int32; iterations (M,) int64)."""
    m = dirs.shape[0]
    c, origin, basis, it, bail = unpack_julia(P)
    fault = fault_of(P)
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
        de, n, _ = orbit(p, c, origin, basis, it, bail, fault)
        steps[live] += 1
        iters[live] += n
        hit = ~(de > eps0 + eps1 * tl) | (de == np.inf)
        status[live[hit]] = HIT
        ref = live[hit & (t_prev[live] >= 0)]
        if refine > 0 and ref.size:
            lo, hi = t_prev[ref].copy(), t[ref].copy()
            for _ in range(refine):
                mid = 0.5 * (lo + hi)
                dm, nm, _ = orbit(eye[None, :] + mid[:, None] * dirs[ref], c, origin, basis, it, bail, fault)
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
    status[live] = EXHAUSTED
    keep = status != MISS
    out_t[keep] = t[keep]
    return out_t, status, steps, iters


def _unescaped(r2: np.ndarray, bail2: float, maxit: int):
    """Yield, once per iteration (at most maxit), the indices whose orbit has not escaped
    (r2 <= bail2 so far); the caller updates r2 in place between yields."""
    live = np.ones(r2.shape, bool)
    for _ in range(maxit):
        live &= r2 <= bail2
        i = np.flatnonzero(live)
        if i.size == 0:
            return
        yield i


def _slice(p: np.ndarray, P: np.ndarray):
    """Scene points (M, 3) to the quaternion components (4 x (M,)) in the kernels' order."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    return [P[4 + m] + x * P[8 + m] + y * P[12 + m] + z * P[16 + m] for m in range(4)]


def normals_analytic(points: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Twin of :func:`qjulia.fractal.kernels.normal_analytic` over points (M, 3) float64.

    Returns unit outward normals (M, 3): the gradient of |q_n| through the
    orbit's Jacobian (3, 4) per point, rescaled by 1e-100 whenever an entry
    exceeds 1e100; (0, 0, 0) where the gradient vanishes or is not finite.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    q0, q1, q2, q3 = _slice(p, P)
    m = p.shape[0]
    J = np.broadcast_to(P[8:20].reshape(1, 3, 4), (m, 3, 4)).copy()
    maxit, bail2 = int(P[20]), P[21]
    r2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    with np.errstate(over="ignore", invalid="ignore"):
        for i in _unescaped(r2, bail2, maxit):
            a0, a1, a2, a3 = q0[i], q1[i], q2[i], q3[i]
            Ji = J[i]
            da, d1, d2, d3 = Ji[:, :, 0], Ji[:, :, 1], Ji[:, :, 2], Ji[:, :, 3]
            Jn = np.empty_like(Ji)
            Jn[:, :, 0] = 2.0 * (a0[:, None] * da - a1[:, None] * d1 - a2[:, None] * d2 - a3[:, None] * d3)
            Jn[:, :, 1] = 2.0 * (a0[:, None] * d1 + da * a1[:, None])
            Jn[:, :, 2] = 2.0 * (a0[:, None] * d2 + da * a2[:, None])
            Jn[:, :, 3] = 2.0 * (a0[:, None] * d3 + da * a3[:, None])
            big = np.abs(Jn).reshape(i.size, 12).max(axis=1) > 1e100
            Jn[big] *= 1e-100
            J[i] = Jn
            t = 2.0 * a0
            q0[i] = a0 * a0 - a1 * a1 - a2 * a2 - a3 * a3 + P[0]
            q1[i] = t * a1 + P[1]
            q2[i] = t * a2 + P[2]
            q3[i] = t * a3 + P[3]
            r2[i] = q0[i] * q0[i] + q1[i] * q1[i] + q2[i] * q2[i] + q3[i] * q3[i]
        g = np.stack([q0 * J[:, k, 0] + q1 * J[:, k, 1] + q2 * J[:, k, 2] + q3 * J[:, k, 3] for k in range(3)], 1)
        return _unit(g)


def _unit(g: np.ndarray) -> np.ndarray:
    """Rows of g (M, 3) divided by their norm; (0, 0, 0) where the norm is 0 or not finite."""
    with np.errstate(over="ignore", invalid="ignore"):
        nn = np.sqrt(g[:, 0] * g[:, 0] + g[:, 1] * g[:, 1] + g[:, 2] * g[:, 2])
        ok = (nn > 0.0) & (nn < np.inf)
        out = np.zeros_like(g)
        out[ok] = g[ok] / nn[ok, None]
    return out


def potential(points: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Twin of :func:`qjulia.fractal.kernels.potential_point`: G = ln|q_n| / 2^n (M,) float64
    at points (M, 3), -inf where |q_n| = 0."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    q0, q1, q2, q3 = _slice(p, P)
    maxit, bail2 = int(P[20]), P[21]
    a = q0 * q0
    b = q1 * q1 + (q2 * q2 + q3 * q3)
    r2 = a + b
    n = np.zeros(r2.shape, np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        for i in _unescaped(r2, bail2, maxit):
            t = 2.0 * q0[i]
            q0[i] = (a[i] + P[0]) - b[i]
            q1[i] = t * q1[i] + P[1]
            q2[i] = t * q2[i] + P[2]
            q3[i] = t * q3[i] + P[3]
            a[i] = q0[i] * q0[i]
            b[i] = q1[i] * q1[i] + (q2[i] * q2[i] + q3[i] * q3[i])
            r2[i] = a[i] + b[i]
            n[i] += 1
        out = np.full(r2.shape, -np.inf)
        pos = r2 > 0.0
        out[pos] = 0.5 * np.log(r2[pos]) * 0.5 ** n[pos]
    return out


def normals_central(points: np.ndarray, P: np.ndarray, h: float) -> np.ndarray:
    """Twin of :func:`qjulia.fractal.kernels.normal_central`: unit central differences (M, 3)
    of the escape potential with step h (scene units); (0, 0, 0) where undefined."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    g = np.empty_like(p)
    with np.errstate(invalid="ignore"):
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            g[:, k] = potential(p + e, P) - potential(p - e, P)
    return _unit(g)


def normals(points: np.ndarray, P: np.ndarray, h: float, central: bool) -> np.ndarray:
    """Twin of :func:`qjulia.fractal.kernels.normals`: (M, 3) unit normals at points (M, 3)."""
    return normals_central(points, P, h) if central else normals_analytic(points, P)


def shadow_rays(points: np.ndarray, light: np.ndarray, P: np.ndarray, R: float, eps: float, softness: float,
                soft: bool, step_scale: float, max_steps: int, *, with_steps: bool = False):
    """Twin of :func:`qjulia.fractal.kernels.shadow_rays`: light visibility (M,) in [0, 1]
    from points (M, 3) towards the unit light direction (3,) inside the ball |p| <= R;
    with_steps: (visibility, each ray's DE evaluations (M,) int32).

    A ray is blocked (0) at the first DE that is not > eps (NaN and +inf included);
    soft shadows take min(softness * DE / t) along the way; steps are
    max(step_scale * DE, eps).
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    c, origin, basis, it, bail = unpack_julia(P)
    fault = fault_of(P)
    m = p.shape[0]
    b = p @ light
    cc = np.einsum("ij,ij->i", p, p) - R * R
    disc = b * b - cc
    t1 = np.where(disc > 0.0, -b + np.sqrt(np.maximum(disc, 0.0)), -1.0)
    res = np.ones(m)
    t = np.zeros(m)
    steps = np.zeros(m, np.int32)
    live = np.arange(m)
    for _ in range(int(max_steps)):
        live = live[t[live] <= t1[live]]
        if live.size == 0:
            break
        tl = t[live]
        d = orbit(p[live] + tl[:, None] * light, c, origin, basis, it, bail, fault)[0]
        steps[live] += 1
        blocked = ~(d > eps) | (d == np.inf)
        res[live[blocked]] = 0.0
        go = ~blocked
        if soft:
            sel = go & (tl > 0.0)
            with np.errstate(divide="ignore"):
                v = softness * d[sel] / tl[sel]
            res[live[sel]] = np.minimum(res[live[sel]], v)
        step = np.maximum(step_scale * d[go], eps)
        live = live[go]
        t[live] = tl[go] + step
    return (res, steps) if with_steps else res
