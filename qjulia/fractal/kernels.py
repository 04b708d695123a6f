"""Numba kernels: scalar kernels (one point, one ray) and their parallel drivers.

The readable reference: the packet kernels of :mod:`qjulia.fractal.packets`, which
the library runs, are checked against these (``backend="scalar"`` runs them, and
the benchmarks time them as the previous kernel). No I/O, no dataclasses:
parameters travel as the packed float64 arrays ``P`` and ``T`` of
:mod:`qjulia.fractal.params`. The numpy twins of these kernels are in
:mod:`qjulia.fractal.reference`; tests assert they agree.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .params import DR2_LIMIT, EXHAUSTED, HIT, MISS
from .ray_rules import sphere_interval

__all__ = ["orbit_point", "orbit_trap", "normal_analytic", "normal_central", "potential_point",
           "sphere_interval", "trace_ray", "trace_rays", "coprime_stride", "normals", "de_points",
           "shadow_rays", "MISS", "HIT", "EXHAUSTED"]


@njit(cache=True, inline="always")
def slice_point(x, y, z, P):
    """Scene point (x, y, z) to the quaternion origin + x e_x + y e_y + z e_z of the slice."""
    return (P[4] + x * P[8] + y * P[12] + z * P[16],
            P[5] + x * P[9] + y * P[13] + z * P[17],
            P[6] + x * P[10] + y * P[14] + z * P[18],
            P[7] + x * P[11] + y * P[15] + z * P[19])


@njit(cache=True, inline="always")
def _orbit(x, y, z, P, want_trap):
    q0, q1, q2, q3 = slice_point(x, y, z, P)
    c0 = P[0]
    c1 = P[1]
    c2 = P[2]
    c3 = P[3]
    maxit = int(P[20])
    bail2 = P[21]
    # a = q0^2, b = |v|^2 kept apart: q^2 = (a - b, 2 q0 v) and |q|^2 = a + b
    a = q0 * q0
    b = q1 * q1 + (q2 * q2 + q3 * q3)
    r2 = a + b
    dr2 = 1.0
    trap = r2
    n = 0
    while n < maxit and r2 <= bail2:
        dr2 = 4.0 * r2 * dr2  # |q'|^2 <- 4 |q|^2 |q'|^2 (no sqrt in the loop)
        t = 2.0 * q0
        q0 = (a + c0) - b
        q1 = t * q1 + c1
        q2 = t * q2 + c2
        q3 = t * q3 + c3
        a = q0 * q0
        b = q1 * q1 + (q2 * q2 + q3 * q3)
        r2 = a + b
        if want_trap and r2 < trap:
            trap = r2
        n += 1
        if dr2 > DR2_LIMIT:
            break
    de = 0.0
    if r2 > bail2 and dr2 <= DR2_LIMIT:
        r = math.sqrt(r2)
        de = 0.5 * r * math.log(r) / math.sqrt(dr2)
        if not (de < math.inf):  # inf (dr2 == 0 at the critical point) or NaN
            de = 0.0
    if P[22] != 0.0 and P[23] <= x <= P[24]:  # fault injection (tests only)
        de = math.nan if P[22] == 1.0 else math.inf
    return de, n, trap


@njit(cache=True, inline="always")
def orbit_point(x, y, z, P):
    """DE at one scene point. Returns (de >= 0, iterations done)."""
    de, n, trap = _orbit(x, y, z, P, False)
    return de, n


@njit(cache=True, inline="always")
def orbit_trap(x, y, z, P):
    """DE at one scene point with its orbit trap: (de >= 0, iterations, min |q|)."""
    de, n, trap = _orbit(x, y, z, P, True)
    return de, n, math.sqrt(trap)


@njit(cache=True)
def normal_analytic(x, y, z, P):
    """Unit gradient of |q_n| (Jacobian of the orbit), the outward normal.

    Returns (nx, ny, nz); (0, 0, 0) when the gradient vanishes or is not finite.
    """
    q0, q1, q2, q3 = slice_point(x, y, z, P)
    J = np.empty((3, 4))
    for k in range(3):
        for m in range(4):
            J[k, m] = P[8 + 4 * k + m]
    maxit = int(P[20])
    bail2 = P[21]
    r2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
    n = 0
    while n < maxit and r2 <= bail2:
        # d(q^2) = q dq + dq q = (2(a da - v.dv), 2(a dv + da v))
        big = 0.0
        for k in range(3):
            da = J[k, 0]
            d1 = J[k, 1]
            d2 = J[k, 2]
            d3 = J[k, 3]
            J[k, 0] = 2.0 * (q0 * da - q1 * d1 - q2 * d2 - q3 * d3)
            J[k, 1] = 2.0 * (q0 * d1 + da * q1)
            J[k, 2] = 2.0 * (q0 * d2 + da * q2)
            J[k, 3] = 2.0 * (q0 * d3 + da * q3)
            for m in range(4):
                a = abs(J[k, m])
                if a > big:
                    big = a
        if big > 1e100:  # only the direction matters: rescale
            for k in range(3):
                for m in range(4):
                    J[k, m] *= 1e-100
        t = 2.0 * q0
        n0 = q0 * q0 - q1 * q1 - q2 * q2 - q3 * q3 + P[0]
        q1 = t * q1 + P[1]
        q2 = t * q2 + P[2]
        q3 = t * q3 + P[3]
        q0 = n0
        r2 = q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3
        n += 1
    g0 = q0 * J[0, 0] + q1 * J[0, 1] + q2 * J[0, 2] + q3 * J[0, 3]
    g1 = q0 * J[1, 0] + q1 * J[1, 1] + q2 * J[1, 2] + q3 * J[1, 3]
    g2 = q0 * J[2, 0] + q1 * J[2, 1] + q2 * J[2, 2] + q3 * J[2, 3]
    nn = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    if not (nn > 0.0 and nn < math.inf):
        return 0.0, 0.0, 0.0
    return g0 / nn, g1 / nn, g2 / nn


@njit(cache=True, inline="always")
def potential_point(x, y, z, P):
    """Continuous escape potential G = ln|q_n| / 2^n at the iteration n the orbit stopped
    (escaped or not), the smooth function whose level sets the DE measures."""
    q0, q1, q2, q3 = slice_point(x, y, z, P)
    maxit = int(P[20])
    bail2 = P[21]
    a = q0 * q0
    b = q1 * q1 + (q2 * q2 + q3 * q3)
    r2 = a + b
    n = 0
    while n < maxit and r2 <= bail2:
        t = 2.0 * q0
        q0 = (a + P[0]) - b
        q1 = t * q1 + P[1]
        q2 = t * q2 + P[2]
        q3 = t * q3 + P[3]
        a = q0 * q0
        b = q1 * q1 + (q2 * q2 + q3 * q3)
        r2 = a + b
        n += 1
    if r2 <= 0.0:
        return -math.inf
    return 0.5 * math.log(r2) * 0.5 ** n


@njit(cache=True)
def normal_central(x, y, z, P, h):
    """Unit central-difference gradient with step h (scene units) of the escape
    potential G = ln|q_n| / 2^n, of which the DE is G / |grad G| up to a factor.

    G, not the DE itself, is differenced: the DE jumps where the escape count
    changes, and its differences there were measured 8 deg off the analytic
    normal at the median of escaped hit points (43 deg at the 99th
    percentile), while G's agree to 0.2 deg at the 99th percentile.
    """
    gx = potential_point(x + h, y, z, P) - potential_point(x - h, y, z, P)
    gy = potential_point(x, y + h, z, P) - potential_point(x, y - h, z, P)
    gz = potential_point(x, y, z + h, P) - potential_point(x, y, z - h, P)
    nn = math.sqrt(gx * gx + gy * gy + gz * gz)
    if not (nn > 0.0 and nn < math.inf):
        return 0.0, 0.0, 0.0
    return gx / nn, gy / nn, gz / nn


@njit(cache=True)
def trace_ray(ex, ey, ez, dx, dy, dz, P, T):
    """Sphere-trace one ray. Returns (t, status, steps, iterations, de, n) where de and
    n are the DE and escape count of the last evaluation.

    status MISS/HIT/EXHAUSTED. A DE that is not > eps (NaN included) is a hit.
    """
    t, t1 = sphere_interval(ex, ey, ez, dx, dy, dz, T[5])
    if t > t1:
        return math.inf, MISS, 0, 0, 0.0, 0
    eps0 = T[0]
    eps1 = T[1]
    k = T[2]
    cap = T[3]
    max_steps = int(T[4])
    refine = int(T[6])
    steps = 0
    iters = 0
    de = 0.0
    n = 0
    status = EXHAUSTED
    t_prev = -1.0
    while steps < max_steps:
        de, n = orbit_point(ex + t * dx, ey + t * dy, ez + t * dz, P)
        steps += 1
        iters += n
        if not (de > eps0 + eps1 * t) or de == math.inf:
            status = HIT
            if refine > 0 and t_prev >= 0.0:
                # bisect [t_prev (DE > eps), t (DE <= eps)] towards the crossing DE = eps
                lo = t_prev
                for _ in range(refine):
                    mid = 0.5 * (lo + t)
                    dm, nm = orbit_point(ex + mid * dx, ey + mid * dy, ez + mid * dz, P)
                    steps += 1
                    iters += nm
                    if dm > eps0 + eps1 * mid and dm != math.inf:
                        lo = mid
                    else:
                        t = mid
                        de = dm
                        n = nm
            break
        t_prev = t
        step = k * de
        if cap > 0.0 and step > cap:
            step = cap
        t += step
        if t > t1:
            status = MISS
            break
    if status == MISS:
        t = math.inf
    return t, status, steps, iters, de, n


def coprime_stride(m: int) -> int:
    """A stride coprime with m for :func:`trace_rays`' load-balancing permutation."""
    for s in (7919, 7907, 7901, 7883):
        if m % s:
            return s
    return 1


@njit(cache=True, parallel=True)
def trace_rays(eye, dirs, P, T, stride, out_t, out_status, out_steps, out_iters):
    """Trace rays from one eye (3,) along dirs (M, 3) unit float64; fills the outputs (M,).

    prange splits the index range into contiguous per-thread chunks; rays are
    visited in the order i = k * stride mod M (stride coprime with M), so every
    thread gets an even spread of the image instead of, say, its empty top half.
    """
    m = dirs.shape[0]
    for k in prange(m):
        i = (k * stride) % m
        t, st, s, it, de, n = trace_ray(eye[0], eye[1], eye[2], dirs[i, 0], dirs[i, 1], dirs[i, 2], P, T)
        out_t[i] = t
        out_status[i] = st
        out_steps[i] = s
        out_iters[i] = it


@njit(cache=True, parallel=True)
def normals(points, P, h, central, out):
    """Unit normals at points (M, 3) into out (M, 3); central=True uses differences with step h."""
    for i in prange(points.shape[0]):
        if central:
            a, b, c = normal_central(points[i, 0], points[i, 1], points[i, 2], P, h)
        else:
            a, b, c = normal_analytic(points[i, 0], points[i, 1], points[i, 2], P)
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c


@njit(cache=True, parallel=True)
def de_points(points, P, out_de, out_n, out_trap):
    """DE, iterations and orbit trap at points (M, 3) float64 into (M,) outputs."""
    for i in prange(points.shape[0]):
        d, n, tr = orbit_trap(points[i, 0], points[i, 1], points[i, 2], P)
        out_de[i] = d
        out_n[i] = n
        out_trap[i] = tr


@njit(cache=True, parallel=True)
def shadow_rays(points, light, P, R, eps, softness, soft, step_scale, max_steps, out, out_steps):
    """Light visibility in [0, 1] from points (M, 3) towards unit light (3,) into out (M,)
    float64; each ray's DE evaluations into out_steps (M,) int32."""
    lx = light[0]
    ly = light[1]
    lz = light[2]
    for i in prange(points.shape[0]):
        px = points[i, 0]
        py = points[i, 1]
        pz = points[i, 2]
        t0, t1 = sphere_interval(px, py, pz, lx, ly, lz, R)
        res = 1.0
        t = 0.0
        k = 0
        for _ in range(max_steps):
            if t > t1:
                break
            de = orbit_point(px + t * lx, py + t * ly, pz + t * lz, P)[0]
            k += 1
            if not (de > eps) or de == math.inf:  # NaN and +inf occlude, never pass
                res = 0.0
                break
            if soft and t > 0.0:
                v = softness * de / t
                if v < res:
                    res = v
            step = step_scale * de
            if step < eps:
                step = eps
            t += step
        out[i] = res
        out_steps[i] = k
