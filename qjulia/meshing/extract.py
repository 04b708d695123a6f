"""Marching cubes per block (scikit-image, Lewiner) and welding across blocks.

Vertices are produced in global grid-index coordinates (float64, voxel
units). Every cube of the grid is triangulated by exactly one marching-cubes
call from its own 8 samples, so the sparse and dense paths give the same
triangles; welding identifies a vertex by the grid edge it lies on (or, for
Lewiner's interior vertices, by its cube), which is exact, unlike welding by
rounded position.

Orientation: the field is negative inside, so faces wind counter-clockwise
seen from outside (outward normals).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["march_blocks", "weld_blocks", "mesh_blocks", "mesh_dense", "weld", "edge_keys"]

_EDGE_TOL = 1e-6


def _mc(volume: np.ndarray, mask: np.ndarray | None = None):
    from skimage.measure import marching_cubes
    if volume.min() >= 0 or volume.max() <= 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    v, f, _, _ = marching_cubes(volume, 0.0, gradient_direction="descent", allow_degenerate=True,
                                method="lewiner", mask=mask)
    return v.astype(np.float64), f


def _edge_keys(verts: np.ndarray, n: int) -> np.ndarray:
    """int64 key of the grid edge each vertex (index coords) lies on; Lewiner's interior
    vertices (more than one fractional coordinate) are keyed by their cube. Column by
    column (axis-1 reductions of a (V, 3) array cost several times as much)."""
    s = n + 2
    key = np.zeros(verts.shape[0], np.int64)
    count = np.zeros(verts.shape[0], np.int8)
    axis = np.zeros(verts.shape[0], np.int64)   # the fractional coordinate, read where it is the only one
    for c in range(3):
        x = verts[:, c]
        r = np.rint(x)
        frac = np.abs(x - r) > _EDGE_TOL
        count += frac
        if c:
            axis += c * frac
        np.copyto(r, np.floor(x), where=frac)
        key *= s
        key += r.astype(np.int64)
    key *= 4
    key += np.where(count == 1, axis, 3)
    return key


def edge_keys(verts: np.ndarray, n: int) -> np.ndarray:
    """(V,) int64 global key of the grid edge each vertex (V, 3) index coords of a grid of n
    cells lies on (the cube, for Lewiner's interior vertices): what welding matches, and
    what the bricks of :mod:`qjulia.distributed` are stitched by."""
    return _edge_keys(np.asarray(verts, np.float64), n)


def weld(verts: np.ndarray, faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices that lie on the same grid edge. verts (V, 3) index coords, n cells per side.

    Returns (unique verts (U, 3) float64, faces (F, 3) int64 into them).
    """
    if verts.shape[0] == 0:
        return verts.reshape(0, 3), faces.reshape(0, 3)
    first, inv = _unique_edges(verts, n)
    return verts[first], inv[faces]


def march_blocks(origins: np.ndarray, values: np.ndarray, *, active: np.ndarray | None = None,
                 chunk: int = 256,
                 progress: Callable[[int, int], None] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Marching cubes on sparse blocks, not yet welded. origins (K, 3) int64, values (K, m, m, m)
    float32, m = bs + 1.

    Blocks are stacked along axis 0 into one atlas volume per chunk (one
    marching-cubes call per chunk); the cubes that straddle two stacked blocks
    are masked out (scikit-image's mask[x] gates the cube [x-1, x] on axis 0,
    checked by the sparse-vs-dense test). active (K, 2, 2, 2) bool restricts
    each block to the cubes of its active sub-blocks. scikit-image returns
    float32 atlas coordinates, so chunk bounds the atlas length (256 blocks of
    m = 9: 2304 samples, a float32 step of 2.4e-4 voxel).

    Returns (verts (V, 3) float64 global index coords, faces (F, 3) int64,
    boundary (V,) bool: the vertex lies on its block's boundary, the only
    vertices another block can share).
    """
    k = values.shape[0]
    if k == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, bool)
    m = values.shape[1]
    vs, fs, bd, nv = [], [], [], 0
    for a in range(0, k, chunk):
        vals = values[a:a + chunk]
        org = origins[a:a + chunk]
        atlas = vals.reshape(-1, m, m)
        if active is None:
            mask = np.ones(atlas.shape, bool)
        else:
            h = (m - 1) // 2
            mb = np.zeros(vals.shape, bool)
            mb[:, 1:, 1:, 1:] = active[a:a + chunk].repeat(h, 1).repeat(h, 2).repeat(h, 3)
            mask = mb.reshape(atlas.shape)
        mask[m::m] = False
        v, f = _mc(atlas, mask)
        if f.shape[0]:
            blk = np.floor(v[:, 0] / m).astype(np.int64)
            v[:, 0] -= blk * m
            b = np.zeros(v.shape[0], bool)
            for c in range(3):   # column by column (an axis-1 any of (V, 3) costs several times as much)
                x = v[:, c]
                b |= (x == 0.0) | (x == m - 1)
                x += org[:, c][blk]
            bd.append(b)
            vs.append(v)
            fs.append(f + nv if nv else f)
            nv += v.shape[0]
        if progress is not None:
            progress(min(a + chunk, k), k)
    if not fs:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, bool)
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(bd)


def weld_blocks(verts: np.ndarray, faces: np.ndarray, boundary: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Weld the output of :func:`march_blocks`: interior vertices are unique already (one
    marching-cubes call made each of them); boundary vertices are merged by grid edge.
    Unreferenced vertices are dropped. Returns (verts (U, 3) float64 index coords,
    faces (F, 3) int32)."""
    if faces.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int32)
    used = np.zeros(verts.shape[0], bool)
    used[faces.ravel()] = True
    bi = np.flatnonzero(boundary & used)
    first, inv = _unique_edges(verts[bi], n)
    remap = np.full(verts.shape[0], -1, np.int32)
    inner = np.flatnonzero(~boundary & used)
    remap[inner] = np.arange(inner.size, dtype=np.int32)
    remap[bi] = inner.size + inv
    out = np.empty((inner.size + first.size, 3))
    np.take(verts, inner, axis=0, out=out[:inner.size])
    np.take(verts, bi[first], axis=0, out=out[inner.size:])
    return out, remap[faces]


def mesh_blocks(origins: np.ndarray, values: np.ndarray, n: int, *, active: np.ndarray | None = None,
                chunk: int = 256,
                progress: Callable[[int, int], None] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate sparse blocks and weld them (:func:`march_blocks` then :func:`weld_blocks`).
    Returns (verts (V, 3) float64 index coords, faces (F, 3) int32)."""
    v, f, b = march_blocks(origins, values, active=active, chunk=chunk, progress=progress)
    return weld_blocks(v, f, b, n)


def _unique_edges(verts: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(first, inv): index of the first vertex of each distinct grid-edge key (sorted by
    key) and, per vertex, the index of its key among them."""
    key = _edge_keys(verts, n)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    new = np.ones(ks.size, bool)
    new[1:] = ks[1:] != ks[:-1]
    inv = np.empty(ks.size, np.int64)
    inv[order] = np.cumsum(new) - 1
    return order[new], inv


def mesh_dense(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate the dense (n+1)^3 field in one call (its vertices are unique already);
    same output convention as mesh_blocks (faces int32)."""
    return _mc(values)
