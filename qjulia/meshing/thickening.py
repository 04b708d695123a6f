"""Thickening by a field union (print.min_thickness_mm): the field smin(f, g) with g the
signed distance to balls around the thin core of a solid, evaluated on the sampler's blocks
and those the balls reach, re-marched there. :func:`thicken_thin` is what the one-process
thicken stage (:func:`qjulia.meshing.stages.thicken.thicken`) runs; the bricked job's thin
and thick tasks (:mod:`qjulia.distributed.bricks`) run :func:`field_on_subs` and
:func:`thickened_blocks` brick by brick (each sample's value depends only on its global
index and the core points within reach of it).
"""
from __future__ import annotations

import numpy as np

from . import printprep
from .extract import march_blocks, weld_blocks
from .sampling import NUDGE, Grid

#: the thickening's ball radius is T / 2 plus this many voxels: marching cubes puts the
#: surface of a tube one or two voxels across up to a third of a voxel inside (measured on
#: torus tubes 2.7 and 5.3 voxels across: 0.37 and 0.16 voxel short in diameter)
THICKEN_MARGIN_VOX = 0.25


#: the width of the smooth minimum where the balls meet the solid, voxels (0: the plain
#: union, a crease). Measured with tools/bench_print.py at 0 / 0.5 / 1 / 2 voxels: classic at
#: 30 mm, T = 0.8 mm, genus 20 -> 24 / 20 / 25 / 20, volume +2.1 / 2.3 / 2.8 / 4.5 %; dust at
#: 60 mm +7.2 / 8.7 / 12.5 / 23.8 %: half a voxel rounds the crease without growing the part
THICKEN_BLEND_VOX = 0.5


def thicken_thin(grid: Grid, P: np.ndarray, level: float, bs: int, subs: np.ndarray, v: np.ndarray,
                 f: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """Thicken the parts of the solid (v, f scene units, on grid) thinner than limit (scene
    units): the field smin(f, g) (a polynomial smooth minimum THICKEN_BLEND_VOX voxels wide)
    with g the signed distance to the balls of radius limit / 2 (+ THICKEN_MARGIN_VOX
    voxels) around the thin core (:func:`printprep.thin_core`), marched
    on the sub-blocks subs (S, 3) (the sampler's active ones, or every one for the dense
    path) and those within reach of the balls (:func:`thickened_blocks`). Returns (verts (V, 3) scene units,
    faces (F, 3) int32, info) or the input and info["core_points"] == 0 when nothing is thin."""
    n_ = printprep.vertex_normals(v, f)
    t = printprep.wall_thickness(v, f, n_)
    core = printprep.thin_core(v, n_, t, limit)
    radius = thicken_radius(limit, grid.h)
    info = {"core_points": int(core.shape[0]), "radius": radius}
    if core.shape[0] == 0:
        return v, f, info
    origins, vals, act, added = thickened_blocks(grid, P, level, bs, subs, core, radius)
    vb, fb, bd = march_blocks(origins, vals, active=act)
    del vals
    vi, fi = weld_blocks(vb, fb, bd, grid.n)
    vi *= grid.h
    vi += grid.lo
    info.update(sub_blocks=int(act.sum()), sub_blocks_added=added)
    return vi, fi, info


def thicken_radius(limit: float, h: float) -> float:
    """The thickening balls' radius (scene units) for a limit T (scene units) on a grid of
    spacing h: T / 2 + THICKEN_MARGIN_VOX voxels."""
    return 0.5 * limit + THICKEN_MARGIN_VOX * h


def thicken_reach(radius: float, h: float) -> float:
    """How far from a core point (scene units) the balls' field is evaluated (beyond: no change)."""
    return radius + 2.0 * h


def thickened_blocks(grid: Grid, P: np.ndarray, level: float, bs: int, subs: np.ndarray, core: np.ndarray,
                     radius: float, *, box: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The thickened field on the blocks to march: the sub-blocks subs (S, 3) int64 and those
    within reach (:func:`thicken_reach`) of the core points core (K, 3) scene units, the field
    re-evaluated on the blocks that hold them (:func:`printprep.field_blocks`), smin with the
    balls' field (radius, scene units) on the blocks that hold a near sub-block. box: (lo, hi
    exclusive) (3,) sub-block indices: only the sub-blocks inside it (a brick's; each sample's
    value depends only on its global index and the core points within reach of it, so two
    bricks agree on the samples they share). Returns (origins (B, 3) int64 first sample
    indices, values (B, bs+1, bs+1, bs+1) float32, active (B, 2, 2, 2) bool, sub-blocks added)."""
    reach = thicken_reach(radius, grid.h)
    # every cube next to a sample within reach is marched, in a block whose samples all see
    # the balls, so the copies of a sample shared by two blocks agree
    near = printprep.blocks_near(core, reach + grid.h, grid.lo, grid.h, bs, grid.n)
    if box is not None:
        near = near[np.all((near >= box[0]) & (near < box[1]), axis=1)]
    allsub = np.unique(np.concatenate([subs, near]), axis=0)
    blk, origins, vals, act = field_on_subs(grid, P, level, bs, allsub)
    m = bs + 1
    # the balls' field only where it can matter: the blocks that hold a near-core sub-block
    hit = np.flatnonzero(np.isin(_block_key(blk), _block_key(near // 2)))
    ar = np.arange(m)
    cell = np.stack(np.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3)
    idx = (origins[hit][:, None, :] + cell[None]).reshape(-1, 3)
    g = printprep.ball_field(grid.lo + idx * grid.h, core, radius, reach=reach)
    sub = vals[hit].reshape(-1)
    k = THICKEN_BLEND_VOX * grid.h
    if k > 0:   # polynomial smooth minimum: a fillet where a tube meets the surface
        gap = np.maximum(k - np.abs(sub - g), 0.0)
        sub[:] = (np.minimum(sub, g) - gap * gap / (4.0 * k)).astype(np.float32)
    else:
        np.minimum(sub, g.astype(np.float32), out=sub)
    small = np.abs(sub) < NUDGE * grid.h          # the nudge off the level, as in the sampler
    sub[small] = np.where(sub[small] < 0, -NUDGE * grid.h, NUDGE * grid.h)
    sub[np.any((idx <= 0) | (idx >= grid.n), axis=1)] = grid.h   # the outer layer stays outside
    vals[hit] = sub.reshape(-1, m, m, m)
    return origins, vals, act, int(allsub.shape[0] - subs.shape[0])


def field_on_subs(grid: Grid, P: np.ndarray, level: float, bs: int,
                  subs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sampler's field (:func:`printprep.field_blocks`) on the blocks holding the unique
    sub-blocks subs (S, 3) int64: (block indices (B, 3) int64, origins (B, 3) int64 first
    sample indices, values (B, bs+1, bs+1, bs+1) float32, active (B, 2, 2, 2) bool: the
    sub-blocks of subs)."""
    blk, inv = np.unique(subs // 2, axis=0, return_inverse=True)
    act = np.zeros((blk.shape[0], 2, 2, 2), bool)
    loc = subs - 2 * blk[inv.ravel()]
    act[inv.ravel(), loc[:, 0], loc[:, 1], loc[:, 2]] = True
    origins = blk * bs
    vals = printprep.field_blocks(origins, bs + 1, grid.lo, grid.h, grid.n, P, level, NUDGE * grid.h)
    return blk, origins, vals, act


def thicken_limit(min_thickness_mm: float, size_mm: float, k_mm: float) -> float:
    """The thickness limit T in scene units at k_mm mm per scene unit (the raw mesh's scale),
    with room for the extent the thickening adds."""
    return min_thickness_mm / k_mm * (1.0 + min_thickness_mm / size_mm)


def _block_key(b: np.ndarray) -> np.ndarray:
    return (b[:, 0] * (1 << 21) + b[:, 1]) * (1 << 21) + b[:, 2]
