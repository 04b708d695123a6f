"""Sparse block sampling of the signed field, driven by the sphere-trace kernel.

The grid: samples at ``lo + (i, j, k) * h`` for integer indices in [0, n]
(n cells per side, (n+1)^3 samples). The field is f = DE - level outside the
set and -level inside (``_grid_kernels.field_sample``); the outer sample layer is
forced outside so the surface always closes.

The sparse sampler never allocates the dense grid:

1. **Seeds.** Grid lines along x, y and z through every block corner
   (denser at low resolution, see :func:`line_spacing`) are marched with
   :func:`qjulia.fractal.grid_kernels.march_lines` (sphere-trace jumps of
   step_scale * f / h samples far from the surface, every sample near it).
   Every sign change found on a line is a grid edge that lies in up to four
   sub-blocks (bs/2 cells), all of which certainly contain surface.
2. **Flood fill.** Sub-blocks are evaluated at global indices inside their
   block's (bs+1)^3 sample array (so neighbours share samples bit for bit
   and a sample shared by two sub-blocks of a block is evaluated once); a
   face with a sign change makes the sub-block across it active.

So every evaluated sub-block holds surface, cost and memory grow with the
surface area, and every connected piece that crosses a seed line is found in
full. Pieces that cross no seed line (smaller than a block in two directions)
are not seeded; ``dense=True`` in the pipeline is the reference.

``backend="numba"`` runs the packet kernels (:mod:`qjulia.fractal.packets`);
``backend="scalar"`` the scalar kernels of :mod:`qjulia.fractal.grid_kernels`
they are checked against (the same mesh).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..fractal import grid_kernels as K
from ..fractal import packets

__all__ = ["Grid", "SparseField", "sample_sparse", "seed_subblocks", "flood_subblocks", "subblocks_per_axis",
           "sample_dense", "NUDGE", "BACKENDS"]

#: "numba": packet kernels; "scalar": the scalar reference kernels
BACKENDS = ("numba", "scalar")

#: field values within NUDGE * h of 0 are pushed to +-NUDGE * h (near-degenerate MC faces otherwise)
NUDGE = 1e-3


@dataclass(frozen=True)
class Grid:
    """Sample lattice: lo (3,) float64 scene units, spacing h > 0, n cells per side."""
    lo: np.ndarray
    h: float
    n: int

    @classmethod
    def cube(cls, half: float, n: int) -> "Grid":
        h = 2.0 * half / n
        return cls(np.full(3, -half, dtype=np.float64), h, int(n))

    @property
    def dense_samples(self) -> int:
        return (self.n + 1) ** 3


@dataclass
class SparseField:
    """Active blocks: origins (K, 3) int64 first sample index, values (K, bs+1, bs+1, bs+1)
    float32, active (K, 2, 2, 2) bool: which sub-blocks hold surface (only their cubes
    are meshed; samples of the others may be placeholders)."""
    bs: int
    origins: np.ndarray
    values: np.ndarray
    stats: dict = field(default_factory=dict)
    active: np.ndarray | None = None


def line_spacing(n: int, bs: int) -> int:
    """Seed-line spacing in samples: every block corner (bs) from n = 128 up; half that
    from 48, a quarter below, where thin pieces can slip between block-corner lines and
    the extra lines are cheap (inside the set a line visits every sample)."""
    if n >= 128:
        return bs
    return max(1, bs // 2 if n >= 48 else bs // 4)


def _line_starts(n: int, spacing: int, axis: int) -> np.ndarray:
    """Start indices (L, 3) of the lines along `axis` every `spacing` samples (interior only)."""
    cs = np.arange(spacing, n, spacing, dtype=np.int64)
    u, v = np.meshgrid(cs, cs, indexing="ij")
    out = np.zeros((u.size, 3), np.int64)
    others = [a for a in range(3) if a != axis]
    out[:, others[0]] = u.ravel()
    out[:, others[1]] = v.ravel()
    return out


def _seed_blocks(grid: Grid, P, level: float, bs: int, nb: int, step_scale: float, near: float,
                 spacing: int | None = None, backend: str = "numba", part: tuple[int, int] = (0, 1)):
    """Keys (b0 * nb + b1) * nb + b2 of the cells of size bs (nb per axis) that hold a
    sign-changing edge of a seed line, the line march's DE evaluations, and the bounding box
    (lo (3,), hi (3,) int64, or None when no line found a sign change) of the lower sample
    index of those edges.

    part (k, K): only the k-th of K contiguous runs of each axis's line list (every line is
    marched from index 0 to n on its own, so the K parts together give the keys of all lines:
    the unit of a distributed seed task)."""
    nudge = NUDGE * grid.h
    keys = []
    evals = 0
    box_lo = np.full(3, np.iinfo(np.int64).max, np.int64)
    box_hi = np.full(3, -1, np.int64)
    if spacing is None:
        spacing = line_spacing(grid.n, bs)
    k_part, n_parts = part
    for axis in range(3):
        starts = _line_starts(grid.n, spacing, axis)
        if n_parts > 1:
            starts = np.array_split(starts, n_parts)[k_part]
        if starts.shape[0] == 0:
            continue
        cap = 16
        while True:
            edges = np.zeros((starts.shape[0], cap), np.int64)
            count = np.zeros(starts.shape[0], np.int64)
            ev = np.zeros(starts.shape[0], np.int64)
            march = packets.march_lines if backend == "numba" else K.march_lines
            march(starts, axis, grid.lo, grid.h, grid.n, level, nudge, step_scale, near, P, edges, count, ev)
            if count.max(initial=0) <= cap:
                break
            cap = int(count.max())
        evals += int(ev.sum())
        li, ei = np.nonzero(np.arange(cap)[None, :] < count[:, None])
        if li.size == 0:
            continue
        pos = starts[li].copy()
        pos[:, axis] = edges[li, ei]
        np.minimum(box_lo, pos.min(axis=0), out=box_lo)
        np.maximum(box_hi, pos.max(axis=0), out=box_hi)
        # the edge [i, i+1] along axis lies in block i // bs; on each other axis a
        # line index u that is a multiple of bs lies on a block face: blocks
        # u/bs - 1 and u/bs share it, otherwise only block u // bs holds it
        b = pos // bs
        others = [a for a in range(3) if a != axis]
        on0 = pos[:, others[0]] % bs == 0
        on1 = pos[:, others[1]] % bs == 0
        for d0 in (-1, 0):
            for d1 in (-1, 0):
                sel = (on0 | (d0 == 0)) & (on1 | (d1 == 0))
                bb = b[sel].copy()
                bb[:, others[0]] += d0
                bb[:, others[1]] += d1
                ok = np.all((bb >= 0) & (bb < nb), axis=1)
                bb = bb[ok]
                keys.append((bb[:, 0] * nb + bb[:, 1]) * nb + bb[:, 2])
    seeds = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    return seeds, evals, ((box_lo, box_hi) if box_hi[0] >= 0 else None)


def _sign_change(a: np.ndarray) -> np.ndarray:
    """(K, ...) -> (K,) bool: the samples of each entry contain both signs."""
    flat = a.reshape(a.shape[0], -1)
    return (flat.min(axis=1) < 0) & (flat.max(axis=1) > 0)


def _check_block(bs: int, backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if bs % 2 or bs < 4:
        raise ValueError("block size must be even and >= 4")


def subblocks_per_axis(n: int, bs: int) -> int:
    """Sub-blocks (bs/2 cells) per axis of a grid of n cells in blocks of bs: 2 ceil(n / bs)."""
    return 2 * (-(-n // bs))


def seed_subblocks(grid: Grid, P: np.ndarray, level: float, *, bs: int = 8, step_scale: float = 0.5,
                   near: float = 2.0, spacing: int | None = None, backend: str = "numba",
                   part: tuple[int, int] = (0, 1)) -> tuple[np.ndarray, int, tuple | None]:
    """Step 1 of :func:`sample_sparse` (the seed lines), alone: (sorted unique int64 keys
    (s0 * ns + s1) * ns + s2 of the sub-blocks (bs/2 cells, ns = :func:`subblocks_per_axis`
    per axis) that hold a sign change of a seed line, DE evaluations, bounding box
    (lo (3,), hi (3,) int64 grid indices, or None) of those sign changes' lower samples).
    part (k, K): the k-th of K parts of the line set; the union of the K parts' keys is
    the keys of part (0, 1). Options as in :func:`sample_sparse`."""
    _check_block(bs, backend)
    sb = bs // 2
    return _seed_blocks(grid, P, level, sb, subblocks_per_axis(grid.n, bs), step_scale, near,
                        spacing=spacing or line_spacing(grid.n, bs), backend=backend, part=part)


def flood_subblocks(grid: Grid, P: np.ndarray, level: float, seeds: np.ndarray, *, bs: int = 8,
                    box: tuple | None = None, batch: int = 8192,
                    progress: Callable[[int, int], None] | None = None,
                    backend: str = "numba") -> tuple[SparseField, np.ndarray]:
    """Step 2 of :func:`sample_sparse` (the flood fill from seed sub-block keys), optionally
    restricted to a box of sub-blocks.

    seeds: int64 sub-block keys as :func:`seed_subblocks` gives them (all inside box).
    box: (lo (3,), hi (3,)) sub-block indices, lo inclusive and hi exclusive, both even
    (whole blocks), or None for the whole grid. The flood visits only sub-blocks inside the
    box; the sub-blocks outside it that a visited sub-block reaches across a face with a
    sign change are returned as well. Returns (SparseField of the box's active blocks,
    sorted unique int64 keys of those sub-blocks outside the box). Every visited sub-block
    is active, and the set a flood visits is the closure of its seeds (independent of the
    visiting order), so floods of boxes that hand each other their outgoing keys until none
    is new visit exactly the sub-blocks one flood of the whole grid visits from the union of
    their seeds; each sample is evaluated from its global index, so its value is the same
    bit for bit.
    """
    _check_block(bs, backend)
    sb = bs // 2
    nb = -(-grid.n // bs)
    ns = 2 * nb                                      # sub-blocks per axis
    if box is None:
        lo, hi = np.zeros(3, np.int64), np.full(3, ns, np.int64)
    else:
        lo, hi = (np.asarray(x, np.int64).reshape(3) for x in box)
        if np.any(lo % 2) or np.any(hi % 2) or np.any(lo < 0) or np.any(hi > ns) or np.any(hi <= lo):
            raise ValueError(f"box must be whole blocks inside the grid's {ns} sub-blocks per axis, got {lo}, {hi}")
    L = hi - lo                                      # sub-blocks per axis of the box
    LB = L // 2                                      # blocks per axis of the box
    queue = np.asarray(seeds, np.int64)
    nudge = NUDGE * grid.h
    m = bs + 1
    sd = np.unique(np.stack([queue // (ns * ns), (queue // ns) % ns, queue % ns], axis=1) // 2,
                   axis=0) if queue.size else np.zeros((0, 3))
    cap = max(64, int(1.3 * len(sd)) + 64)   # the flood fill rarely adds many blocks to the seeds
    values = np.full((cap, m, m, m), np.nan, np.float32)
    origins = np.zeros((cap, 3), np.int64)
    active = np.zeros((cap, 2, 2, 2), bool)
    # flat lookup tables over the box (the whole grid: N^3 / 512 int32 + N^3 / 64 bool, 25 MB at N = 1024)
    slot_of = np.full(int(LB.prod()), -1, np.int32)
    visited = np.zeros(int(L.prod()), bool)
    outgoing = []
    n_slots = 0
    n_eval = 0
    n_sub = 0

    def local_key(si):   # box-local flat index of sub-block coordinates si (K, 3) (the global key for box None)
        li = si - lo
        return (li[:, 0] * L[1] + li[:, 1]) * L[2] + li[:, 2]

    while queue.size:
        queue = np.unique(queue)
        qs = np.stack([queue // (ns * ns), (queue // ns) % ns, queue % ns], axis=1)
        queue = queue[~visited[local_key(qs)]]
        if queue.size == 0:
            break
        new_keys = []
        for a in range(0, queue.size, batch):
            keys = queue[a:a + batch]
            si = np.stack([keys // (ns * ns), (keys // ns) % ns, keys % ns], axis=1)
            visited[local_key(si)] = True
            bi = si // 2
            lb = bi - lo // 2
            bkey = (lb[:, 0] * LB[1] + lb[:, 1]) * LB[2] + lb[:, 2]
            ub, first = np.unique(bkey, return_index=True)
            fresh = ub[slot_of[ub] < 0]
            if fresh.size:
                need = n_slots + fresh.size
                if need > values.shape[0]:
                    grow = max(need - values.shape[0], values.shape[0])
                    values = np.concatenate([values, np.full((grow, m, m, m), np.nan, np.float32)])
                    origins = np.concatenate([origins, np.zeros((grow, 3), np.int64)])
                    active = np.concatenate([active, np.zeros((grow, 2, 2, 2), bool)])
                slot_of[fresh] = np.arange(n_slots, need, dtype=np.int32)
                fb = np.stack([fresh // (LB[1] * LB[2]), (fresh // LB[2]) % LB[1], fresh % LB[2]], axis=1)
                origins[n_slots:need] = (fb + lo // 2) * bs
                n_slots = need
            slots = slot_of[bkey].astype(np.int64)
            local = si - 2 * bi
            ev = np.zeros(keys.size, np.int64)
            evaluate = packets.eval_subblocks if backend == "numba" else K.eval_subblocks
            evaluate(values, origins, slots, local, sb, grid.lo, grid.h, grid.n, level, nudge, P, ev)
            n_eval += int(ev.sum())
            n_sub += keys.size
            vals = np.empty((keys.size, sb + 1, sb + 1, sb + 1), np.float32)
            K.gather_subblocks(values, slots, local, sb, vals)
            act = _sign_change(vals)
            active[slots[act], local[act, 0], local[act, 1], local[act, 2]] = True
            for axis in range(3):
                for side in (0, 1):
                    face = np.take(vals, 0 if side == 0 else sb, axis=axis + 1)
                    go = _sign_change(face) & act
                    nbk = si[go].copy()
                    nbk[:, axis] += -1 if side == 0 else 1
                    ok = np.all((nbk >= 0) & (nbk < ns), axis=1)
                    nbk = nbk[ok]
                    inside = np.all((nbk >= lo) & (nbk < hi), axis=1)
                    gk = (nbk[:, 0] * ns + nbk[:, 1]) * ns + nbk[:, 2]
                    new_keys.append(gk[inside])
                    if not inside.all():
                        outgoing.append(gk[~inside])
            if progress is not None:
                progress(n_sub, n_sub + max(queue.size - a - keys.size, 0))
        queue = np.concatenate(new_keys) if new_keys else np.zeros(0, np.int64)
    k = n_slots
    keep = np.flatnonzero(active[:k].reshape(k, 8).any(axis=1))   # (k, 8): k may be 0
    o = origins[keep]
    # one gather in a deterministic order (independent of the flood-fill order)
    idx = keep[np.lexsort((o[:, 2], o[:, 1], o[:, 0]))] if keep.size else keep
    values, origins, active = values[idx], origins[idx], active[idx]
    np.copyto(values, np.float32(grid.h), where=np.isnan(values))  # never evaluated: outside, masked in MC
    stats = {
        "de_evals": int(n_eval),
        "evaluated_subblocks": int(n_sub),
        "active_subblocks": int(active.sum()),
        "active_blocks": int(origins.shape[0]),
        "blocks_total": int(nb ** 3),
        "block": bs,
    }
    out = np.unique(np.concatenate(outgoing)) if outgoing else np.zeros(0, np.int64)
    return SparseField(bs, origins, values, stats, active), out


def sample_sparse(grid: Grid, P: np.ndarray, level: float, *, bs: int = 8, step_scale: float = 0.5,
                  near: float = 2.0, batch: int = 8192,
                  progress: Callable[[int, int], None] | None = None, backend: str = "numba",
                  spacing: int | None = None) -> SparseField:
    """Sample only the sub-blocks that hold the surface f = 0 (see module docs).

    Blocks of bs cells are the storage and marching-cubes unit; the flood fill
    runs on their 2 x 2 x 2 sub-blocks of bs/2 cells, whose shared samples are
    evaluated once, so a block far from the surface on one side costs half or
    less. step_scale: safety factor on the DE jumps of the seed march (< 1
    because the DE is an estimate, not a true distance). near: field value
    (voxels) below which the seed march visits every sample. backend: BACKENDS.
    spacing: seed-line spacing in samples (default :func:`line_spacing`); denser lines
    find smaller pieces (a piece that crosses no line is not seeded).

    The two steps are :func:`seed_subblocks` and :func:`flood_subblocks` (which the
    bricked jobs of :mod:`qjulia.distributed` run piece by piece).
    """
    _check_block(bs, backend)
    seeds, line_evals, _ = seed_subblocks(grid, P, level, bs=bs, step_scale=step_scale, near=near,
                                          spacing=spacing, backend=backend)
    sf, _ = flood_subblocks(grid, P, level, seeds, bs=bs, batch=batch, progress=progress, backend=backend)
    sf.stats = {
        "de_evals": int(line_evals + sf.stats["de_evals"]),
        "line_evals": int(line_evals),
        "seed_blocks": int(seeds.size),
        **{k: v for k, v in sf.stats.items() if k != "de_evals"},
        "line_spacing": spacing or line_spacing(grid.n, bs),
    }
    return sf


def sample_dense(grid: Grid, P: np.ndarray, level: float) -> np.ndarray:
    """Every sample of the grid: (n+1, n+1, n+1) float32 (the reference path)."""
    out = np.empty((grid.n + 1,) * 3, np.float32)
    K.eval_dense(grid.lo, grid.h, grid.n, level, NUDGE * grid.h, P, out)
    return out
