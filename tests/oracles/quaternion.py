"""Quaternion algebra on (..., 4) float64 arrays, components (r, i, j, k).

The reference oracle for the numba kernels: slow, obvious, vectorised.
"""
from __future__ import annotations

import numpy as np

__all__ = ["qmul", "qsquare", "qnorm2"]


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a*b of (..., 4) arrays (broadcasting); not commutative."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
    b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
    return np.stack([
        a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0,
    ], axis=-1)


def qsquare(q: np.ndarray) -> np.ndarray:
    """q*q = (r^2 - |v|^2, 2 r v) for (..., 4) arrays."""
    q = np.asarray(q, dtype=np.float64)
    r = q[..., :1]
    v = q[..., 1:]
    return np.concatenate([r * r - np.sum(v * v, axis=-1, keepdims=True), 2.0 * r * v], axis=-1)


def qnorm2(q: np.ndarray) -> np.ndarray:
    """|q|^2 of (..., 4) arrays, shape (...)."""
    q = np.asarray(q, dtype=np.float64)
    return np.sum(q * q, axis=-1)


def ball_level_radius(level: float) -> float:
    """For c = 0 (the unit ball, DE(p) = 0.5 |p| ln |p| exactly): the radius r > 1 of the
    surface DE = level, by bisection (200 halvings of [1, 3])."""
    import math
    a, b = 1.0, 3.0
    for _ in range(200):
        m = 0.5 * (a + b)
        a, b = (m, b) if 0.5 * m * math.log(m) < level else (a, m)
    return 0.5 * (a + b)
