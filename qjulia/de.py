"""Numpy reference distance estimator, escape radius and dust test.

This module is the slow, obvious twin of ``_kernels``: the same operations in
the same order, vectorised over points, so the two agree to rounding.

Field convention: ``de(p) >= 0`` everywhere; 0 for points whose orbit never
escapes (the filled Julia set) and for points whose running derivative leaves
the float64 range (their DE is 0 to machine precision). The signed mesh field
is ``f = de - level`` with the interior (de = 0) negative.
"""
from __future__ import annotations

import math

import numpy as np

from .scene import Julia, escape_radius_of

__all__ = ["DR2_LIMIT", "de", "orbit", "escape_radius", "is_dust", "julia_frame"]

#: running derivative squared above which the DE is 0 to double precision
DR2_LIMIT = 1e300


def escape_radius(c) -> float:
    """R(c) = 1/2 + sqrt(1/4 + |c|)."""
    return escape_radius_of(c)


def julia_frame(julia: Julia) -> tuple[np.ndarray, np.ndarray]:
    """(origin (4,), basis (3, 4)) of the slice; see :attr:`Julia.frame`."""
    return julia.frame


def orbit(points: np.ndarray, c, origin, basis, iterations: int, bailout: float):
    """Iterate q <- q^2 + c from the slice points.

    points: (..., 3) float64 scene coordinates. Returns (de, n, trap):
    de (...) float64 >= 0, n (...) int64 iterations done, trap (...) float64
    the minimum |q| along the orbit (orbit trap at the origin).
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
        out[e] = 0.5 * r[e] * np.log(r[e]) / np.sqrt(dr2[e])
        out[~np.isfinite(out)] = 0.0
    return out.reshape(shape), n.reshape(shape), np.sqrt(trap).reshape(shape)


def de(points: np.ndarray, julia: Julia, iterations: int | None = None) -> np.ndarray:
    """DE of the scene's Julia set at (..., 3) float64 points; (...) float64 >= 0."""
    origin, basis = julia.frame
    it = julia.iterations if iterations is None else iterations
    return orbit(points, julia.c, origin, basis, it, julia.bailout)[0]


def is_dust(c, max_iter: int = 4096) -> bool:
    """True when the Julia set of c is totally disconnected ("dust").

    The shape depends only on (Re c, |Im c|); it is connected exactly when the
    complex number z = Re c + i|Im c| lies in the Mandelbrot set, i.e. the
    critical orbit 0 -> z -> z^2 + z ... stays bounded. Points within ~1e-3 of
    the Mandelbrot boundary may be misclassified at the default max_iter.
    """
    z0 = complex(float(c[0]), math.sqrt(sum(float(x) ** 2 for x in c[1:])))
    z = 0j
    for _ in range(max_iter):
        z = z * z + z0
        if abs(z) > 2.0:
            return True
    return False
