"""Packed parameter arrays shared by the numba kernels and their numpy twins.

Kernels never see Python objects: the fractal travels as ``P`` and the tracer
policy as ``T``, both float64 arrays.

P (25,): [0:4] c, [4:8] slice origin, [8:12] e_x, [12:16] e_y, [16:20] e_z,
         [20] max iterations, [21] bailout^2,
         [22:25] fault injection for tests: mode (0 none, 1 NaN, 2 +inf) and the slab
         lo <= x <= hi (scene x) where the DE is replaced by that value after the
         kernel's own non-finite guard. Always 0 outside tests.
T (7,):  [0] fixed eps, [1] eps per unit t (pixel footprint), [2] step scale,
         [3] max step (0 = none), [4] max steps, [5] bounding radius,
         [6] bisection steps that refine a hit towards DE = eps (0 = none).

This module does not import numba, so the numpy twins run without it.
"""
from __future__ import annotations

import numpy as np

from ..scene import Julia

__all__ = ["DR2_LIMIT", "MISS", "HIT", "EXHAUSTED", "FAULT_NAN", "FAULT_INF", "pack_julia", "trace_params",
           "unpack_julia", "fault_of"]

#: running derivative squared above which the DE is 0 to double precision
DR2_LIMIT = 1e300

# ray status codes
MISS = 0
HIT = 1
EXHAUSTED = 2  # max_steps reached inside the bounding sphere: counted as a hit

# fault-injection modes (tests only): the DE returns this value inside the slab
FAULT_NAN = 1
FAULT_INF = 2


def pack_julia(julia: Julia, iterations: int | None = None, *,
               fault: tuple[int, float, float] | None = None) -> np.ndarray:
    """Packed kernel parameters P (25,) float64 (layout in the module docstring).

    fault: (mode, x_lo, x_hi) makes every DE evaluation with x in [x_lo, x_hi]
    return NaN (mode FAULT_NAN) or +inf (FAULT_INF): the tests' way to check that
    every consumer treats a non-finite DE as a hit (inside), never a miss.
    """
    origin, basis = julia.frame
    it = julia.iterations if iterations is None else iterations
    if not isinstance(it, int):
        raise ValueError("iterations must be resolved to an integer before packing")
    f = (0.0, 0.0, 0.0) if fault is None else tuple(float(x) for x in fault)
    return np.concatenate([np.asarray(julia.c, float), origin, basis.ravel(),
                           [float(it), julia.bailout ** 2], f]).astype(np.float64)


def unpack_julia(P: np.ndarray):
    """(c (4,), origin (4,), basis (3, 4), iterations, bailout) from a packed P."""
    return P[0:4], P[4:8], P[8:20].reshape(3, 4), int(P[20]), float(np.sqrt(P[21]))


def fault_of(P: np.ndarray) -> tuple[int, float, float]:
    """(mode, x_lo, x_hi) of the packed fault injection (mode 0: none)."""
    return int(P[22]), float(P[23]), float(P[24])


def trace_params(julia: Julia, eps_fixed: float, eps_per_t: float, step_scale: float,
                 max_step: float, max_steps: int, eye_distance: float = 0.0,
                 refine: int = 0) -> np.ndarray:
    """Packed tracer parameters T (7,) float64 (layout in the module docstring).

    The tracing ball is the slice's escape ball grown by 4 * eps (eps at the
    far side of the ball): the hit region {DE <= eps} reaches beyond R(c) (for
    c = 0 it is the ball of radius ~1 + 2 eps), and a ray must start outside it.
    """
    r = julia.slice_radius
    eps_far = eps_fixed + eps_per_t * (eye_distance + r)
    return np.array([eps_fixed, eps_per_t, step_scale, max_step, max_steps, r + 4.0 * eps_far, refine],
                    dtype=np.float64)
