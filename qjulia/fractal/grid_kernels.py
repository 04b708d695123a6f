"""Numba kernels of the mesher: the signed field at grid indices, the seed-line march,
sub-block and dense evaluation: scalar code, one sample per step, the readable
reference of the packet versions in :mod:`qjulia.fractal.packets`. No I/O, no
dataclasses; P is packed as in :mod:`qjulia.fractal.params`.

The numpy twin of the field is :func:`qjulia.fractal.reference.orbit` (f = DE - level);
tests assert the sparse path built on these kernels reproduces the dense one face for face,
and the packet kernels reproduce these.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .kernels import orbit_point
from .ray_rules import jump_target


@njit(cache=True, inline="always")
def field_sample(i, j, k, lo, h, n, level, nudge, P):
    """Signed field f = DE - level (interior -level) at grid index (i, j, k), float32.

    A non-finite DE counts as inside (f = -level), like a hit of the tracer.

    Samples on the outer grid layer (index 0 or n on any axis) are forced to be
    outside (>= h) so the surface closes. Values within nudge of 0 are pushed
    to +-nudge, so no marching-cubes vertex lies within ~nudge/h voxels of a
    sample (near-coincident vertices merge in float32 files and break
    watertightness).
    """
    if i <= 0 or j <= 0 or k <= 0 or i >= n or j >= n or k >= n:
        return np.float32(h)
    d = orbit_point(lo[0] + i * h, lo[1] + j * h, lo[2] + k * h, P)[0]
    if not (d < math.inf):  # NaN or +inf: a non-finite DE is inside, never outside
        d = 0.0
    v = d - level
    if abs(v) < nudge:
        v = -nudge if v < 0.0 else nudge
    return np.float32(v)


@njit(cache=True, parallel=True)
def eval_dense(lo, h, n, level, nudge, P, out):
    """Every sample of the (n+1)^3 grid into out (n+1, n+1, n+1) float32."""
    m = n + 1
    for i in prange(m):
        for j in range(m):
            for k in range(m):
                out[i, j, k] = field_sample(i, j, k, lo, h, n, level, nudge, P)


@njit(cache=True, inline="always")
def _line_sample(axis, i, b0, b1, b2, lo, h, n, level, nudge, P):
    if axis == 0:
        return field_sample(i, b1, b2, lo, h, n, level, nudge, P)
    if axis == 1:
        return field_sample(b0, i, b2, lo, h, n, level, nudge, P)
    return field_sample(b0, b1, i, lo, h, n, level, nudge, P)


@njit(cache=True, parallel=True)
def march_lines(starts, axis, lo, h, n, level, nudge, step_scale, near, P, out_edges, out_count, out_evals):
    """Find sign changes of the field along grid lines with the sphere-trace kernel.

    starts: (L, 3) int64 grid indices of each line (the index along `axis` is ignored).
    Each line is marched from index 0 to n over grid samples: where the field
    is above `near` voxels the march jumps floor(step_scale * f / h) >= 1
    samples (f/h underestimates the distance in voxels up to the DE's error,
    which step_scale < 1 absorbs); nearer it visits every sample. A jump that
    lands on the other sign is re-scanned sample by sample, so no crossing is
    skipped. Each sign change between samples i and i+1 is written to
    out_edges[l, e] = i while there is room; out_count[l] holds how many were
    found (more than the room: the caller re-runs with more), out_evals[l] the
    number of DE evaluations.
    """
    cap = out_edges.shape[1]
    for l in prange(starts.shape[0]):
        b0 = starts[l, 0]
        b1 = starts[l, 1]
        b2 = starts[l, 2]
        cnt = 0
        i = 0
        v = _line_sample(axis, 0, b0, b1, b2, lo, h, n, level, nudge, P)
        ev = 1
        while i < n:
            j = jump_target(i, v, h, n, step_scale, near)
            w = _line_sample(axis, j, b0, b1, b2, lo, h, n, level, nudge, P)
            ev += 1
            if (w < 0) != (v < 0):
                if j == i + 1:
                    if cnt < cap:
                        out_edges[l, cnt] = i
                    cnt += 1
                else:
                    a = i
                    va = v
                    for m in range(i + 1, j + 1):
                        if m == j:
                            vm = w
                        else:
                            vm = _line_sample(axis, m, b0, b1, b2, lo, h, n, level, nudge, P)
                            ev += 1
                        if (vm < 0) != (va < 0):
                            if cnt < cap:
                                out_edges[l, cnt] = a
                            cnt += 1
                        a = m
                        va = vm
            i = j
            v = w
        out_count[l] = cnt
        out_evals[l] = ev


@njit(cache=True, parallel=True)
def eval_subblocks(values, origins, slots, subs, sb, lo, h, n, level, nudge, P, out_evals):
    """Fill the samples of sub-blocks (sb+1)^3 inside block arrays, skipping known ones.

    values: (K, m, m, m) float32 block samples, NaN where not yet evaluated;
    origins: (K, 3) int64 first sample index of each block; task t evaluates the
    sub-block subs[t] (3,) of block slots[t]. Neighbouring sub-blocks share face
    samples: each is evaluated once, unless two tasks reach it at the same time
    (both then write the same value). out_evals[t]: DE evaluations of task t.
    """
    for t in prange(slots.shape[0]):
        s = slots[t]
        a0 = subs[t, 0] * sb
        b0 = subs[t, 1] * sb
        c0 = subs[t, 2] * sb
        ev = 0
        for i in range(sb + 1):
            for j in range(sb + 1):
                for k in range(sb + 1):
                    if np.isnan(values[s, a0 + i, b0 + j, c0 + k]):
                        values[s, a0 + i, b0 + j, c0 + k] = field_sample(
                            origins[s, 0] + a0 + i, origins[s, 1] + b0 + j, origins[s, 2] + c0 + k,
                            lo, h, n, level, nudge, P)
                        ev += 1
        out_evals[t] = ev


@njit(cache=True)
def gather_subblocks(values, slots, subs, sb, out):
    """Copy sub-block samples (T, sb+1, sb+1, sb+1) out of the block arrays (one thread: a
    copy, not worth a parallel loop's compile)."""
    for t in range(slots.shape[0]):
        s = slots[t]
        a0 = subs[t, 0] * sb
        b0 = subs[t, 1] * sb
        c0 = subs[t, 2] * sb
        for i in range(sb + 1):
            for j in range(sb + 1):
                for k in range(sb + 1):
                    out[t, i, j, k] = values[s, a0 + i, b0 + j, c0 + k]
