"""The seed lines, checked by counting what they would miss on planted pieces: a small c = 0
ball (DE = 0.5 |p| ln |p| exactly, so its inside is exactly |p| < r_L) a few voxels across,
placed at many offsets from the lines on a grid much larger than the ball. The expected
seeds are worked out independently of the sampler: grid lines at the documented spacing
(every block corner from n = 128, half that from 48, a quarter below), the sign changes of
the exact inside test along each line, and every sub-block whose closed box holds such an
edge. The sampler must find exactly those sub-blocks: a ball that slips between the lines is
missed (and counted), one that a line crosses is seeded in every sub-block its edges touch.

The grid's far field tests the march's safety factor: there the c = 0 DE overstates the
distance (0.5 r ln r grows faster than r beyond r ~ 5), so a march that jumps the full DE
(step_scale 1) leaps over the ball; the sampler's 0.5 must not.

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import math

import numpy as np
import pytest

from qjulia.fractal.params import pack_julia
from qjulia.meshing.sampling import Grid, sample_sparse, seed_subblocks, subblocks_per_axis
from qjulia.scene import Julia
from oracles.quaternion import ball_level_radius as level_radius

BALL = Julia(c=(0, 0, 0, 0), iterations=30, bailout=1e3)
LEVEL = 0.05




R_L = level_radius(LEVEL)


def expected_seeds(n, bs, spacing, centre_idx, h):
    """Sorted sub-block keys holding a sign change of a seed line, from first principles."""
    sb = bs // 2
    ns = subblocks_per_axis(n, bs)
    keys = set()
    idx = np.arange(n + 1)
    for axis in range(3):
        o = [a for a in range(3) if a != axis]
        for u in range(spacing, n, spacing):
            for w in range(spacing, n, spacing):
                pos = np.zeros((n + 1, 3))
                pos[:, axis] = idx
                pos[:, o[0]] = u
                pos[:, o[1]] = w
                r = np.linalg.norm((pos - centre_idx) * h, axis=1)
                assert np.all(np.abs(r - R_L) > 1e-7)           # no sample on the surface itself
                inside = (r < R_L) & np.all((pos > 0) & (pos < n), axis=1)
                for i in np.flatnonzero(inside[:-1] != inside[1:]):
                    # sub-blocks whose closed box [s sb, (s + 1) sb] holds the edge
                    along = [i // sb]
                    s0 = [s for s in range(ns) if s * sb <= u <= (s + 1) * sb]
                    s1 = [s for s in range(ns) if s * sb <= w <= (s + 1) * sb]
                    for a in along:
                        for b in s0:
                            for c in s1:
                                s = [0, 0, 0]
                                s[axis], s[o[0]], s[o[1]] = a, b, c
                                keys.add((s[0] * ns + s[1]) * ns + s[2])
    return np.array(sorted(keys), np.int64)


def planted(n, centre_idx, h):
    """The grid of n cells of spacing h that puts the ball's centre at index centre_idx."""
    return Grid(-np.asarray(centre_idx, float) * h, h, n)


# ball 2.6 voxels in radius: the lines 4 apart (n = 64, blocks of 8) miss it when its centre
# is near the middle between lines in two axes of every line direction
OFFSETS = [(32.0, 32.0, 32.0), (34.0, 34.0, 34.0), (33.9, 34.1, 33.0), (34.0, 34.0, 31.7), (30.2, 34.0, 35.9),
           (36.3, 29.8, 32.0), (33.5, 33.5, 33.5), (34.2, 33.8, 34.1), (28.0, 34.0, 38.0), (24.0, 40.0, 36.0),
           (30.0, 30.0, 34.0), (30.1, 37.9, 34.1), (33.9, 34.1, 37.95)]


@pytest.mark.parametrize("n, bs", [(64, 8), (40, 8), (128, 8), (64, 16), (63, 8), (47, 8)])
def test_seed_lines_find_exactly_what_crosses_them(n, bs):
    """At each offset the seeds are exactly the independent ones; over the offsets some balls
    are missed (no line sample inside) and some found. The ball's radius is 0.65 line
    spacings (of 4, 2, 8, 8, 4, 2 samples), placed alike relative to the lines; odd n too. Catches: lines at
    every block corner from 48 (spacing 8 at n = 64), a quarter-block spacing lost below 48, lines
    along two axes only, the edge on a block face not given to the block below it, the
    seeds of a march that jumps the full DE (no safety factor)."""
    spacing = bs if n >= 128 else bs // 2 if n >= 48 else max(1, bs // 4)     # the documented spacing
    h = R_L / (2.6 * spacing / 4)
    P = pack_julia(BALL)
    found = missed = 0
    for off in OFFSETS:
        base = spacing * round(n / 2 / spacing)                # a line near the middle
        c = base + (np.asarray(off) - 32.0) * spacing / 4       # the same place relative to the lines
        want = expected_seeds(n, bs, spacing, c, h)
        keys, evals, box = seed_subblocks(planted(n, c, h), P, LEVEL, bs=bs)
        assert np.array_equal(keys, want), (off, sorted(set(want) - set(keys)), sorted(set(keys) - set(want)))
        if want.size:
            found += 1
            assert box is not None
        else:
            missed += 1
            assert box is None
    assert found >= 3 and missed >= 2, (found, missed)


def test_the_planted_ball_needs_the_safety_factor():
    """The control that keeps the fixture adversarial: at step_scale 1 the march leaps over
    the ball from the far field at some offsets (so a sampler without its factor fails the
    test above); at the default it finds exactly the expected seeds."""
    n, bs, spacing = 64, 8, 4
    h = R_L / 2.6
    P = pack_julia(BALL)
    wrong = 0
    for off in OFFSETS:
        want = expected_seeds(n, bs, spacing, np.asarray(off), h)
        full, _, _ = seed_subblocks(planted(n, off, h), P, LEVEL, bs=bs, step_scale=1.0)
        wrong += not np.array_equal(full, want)
    assert wrong >= 3


def test_a_missed_piece_is_absent_from_the_mesh_and_a_found_one_complete():
    """The flood from the seeds: a ball the lines miss gives no active sub-block at all; one
    they cross is meshed entirely (every sub-block with a sign change on its faces is active,
    the same set as the dense grid's)."""
    n, bs = 64, 8
    h = R_L / 2.6
    P = pack_julia(BALL)
    miss = sample_sparse(planted(n, (34.0, 34.0, 34.0), h), P, LEVEL, bs=bs)
    assert miss.stats["seed_blocks"] == 0 and miss.origins.shape[0] == 0
    hit = sample_sparse(planted(n, (33.9, 34.1, 33.0), h), P, LEVEL, bs=bs)
    assert hit.stats["seed_blocks"] > 0
    # every sub-block of the ball's surface: the sub-blocks whose closed box holds a sample
    # inside and one outside (from first principles, as above)
    c = np.array([33.9, 34.1, 33.0])
    sb, ns = bs // 2, subblocks_per_axis(n, bs)
    want = set()
    for s in np.ndindex(ns, ns, ns):
        lo = np.array(s) * sb
        ar = [np.arange(lo[k], min(lo[k] + sb, n) + 1) for k in range(3)]
        g = np.stack(np.meshgrid(*ar, indexing="ij"), -1).reshape(-1, 3)
        r = np.linalg.norm((g - c) * h, axis=1)
        ins = (r < R_L) & np.all((g > 0) & (g < n), axis=1)
        if ins.any() and not ins.all():
            want.add(s)
    got = set()
    for o, a in zip(hit.origins, hit.active):
        for k in np.ndindex(2, 2, 2):
            if a[k]:
                got.add(tuple(int(x) for x in o // sb + np.array(k)))
    assert got == want
