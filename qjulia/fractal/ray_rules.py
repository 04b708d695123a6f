"""The two rules the scalar kernels and the packet kernels share, each written once (their
results are compared bit for bit): where a ray enters and leaves the bounding ball, and how
far the mesher's seed-line march jumps. Kept apart from both kernel modules so that loading
the packet kernels does not import the scalar ones (each module is source a command would
otherwise compile on every start)."""
from __future__ import annotations

import math

from numba import njit

__all__ = ["sphere_interval", "jump_target"]


@njit(cache=True, inline="always")
def sphere_interval(ex, ey, ez, dx, dy, dz, R):
    """Ray o + t d (|d| = 1) against the ball |p| <= R: (t0, t1), t0 > t1 if missed."""
    b = ex * dx + ey * dy + ez * dz
    cc = ex * ex + ey * ey + ez * ez - R * R
    disc = b * b - cc
    if disc <= 0.0:
        return 1.0, -1.0
    s = math.sqrt(disc)
    t1 = -b + s
    t0 = -b - s
    if t0 < 0.0:
        t0 = 0.0
    return t0, t1


@njit(cache=True, inline="always")
def jump_target(i, v, h, n, step_scale, near):
    """The next sample index of the seed-line march from sample i of field value v:
    i + floor(step_scale * v / h) when that is more than one sample on and v is over
    `near` voxels, else i + 1; at most n."""
    dist = v / h
    j = i + 1
    if dist > near:
        jump = int(math.floor(step_scale * dist))
        if jump > 1:
            j = i + jump
        if j > n:
            j = n
    return j
