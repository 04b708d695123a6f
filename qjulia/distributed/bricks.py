"""Bricked meshing: the tasks of an out-of-core mesh job, and how their results fit together.

The grid of n cells (blocks of bs cells, sub-blocks of bs/2, see
:mod:`qjulia.meshing.sampling`) is cut into bricks of ``brick`` cells per side (a multiple
of bs). A job runs

1. **seed tasks** (:func:`seed_task`): parts of the global seed-line set, each line marched
   from index 0 to n exactly as one process marches it (a line restricted to a brick would
   jump differently and find other sign changes), giving the seed sub-blocks; the driver
   hands each brick the seeds inside it;
2. **brick tasks** (:func:`brick_task`): the flood fill from a brick's seeds restricted to
   the brick (its samples reach one sample layer into the next brick, the far faces of its
   blocks), marching cubes on global grid indices, welding, the degenerate faces removed,
   and simplification to the tolerance with the brick's boundary vertices locked
   (:func:`simplify_locked`). The flood cannot see past the brick: a surface piece seeded in
   one brick that continues into a neighbour whose own seeds miss it is handed on. A brick
   reports the sub-blocks across its faces that its flood reached (``outgoing``) and the
   sub-blocks of its own boundary layer it visited, and the driver runs follow-up rounds of
   brick tasks with the new seeds until none is new (:func:`new_seeds`). The union of the
   floods is the single-process flood exactly (the flood visits the closure of its seeds);
   each sample comes from its global index, so the values agree bit for bit;
3. **stitching** (:func:`stitch`) by the global grid-edge keys of the locked vertices
   (the exact welding of :func:`qjulia.meshing.extract.edge_keys`), the components
   selected by their raw face counts over all bricks as one process selects them.

Every task is a pure function of (spec, brick, seeds): deterministic, retry-safe and
runnable without Dask. Results are dicts of numpy arrays (cacheable with
:func:`qjulia.distributed.cache.pack_arrays`).

Units: grid index coordinates inside a task, scene units in its result; the simplifier runs
in millimetres at ``spec.k_mm`` mm per scene unit (pymeshlab's quadric collapse is not
scale-free; its error model was measured in mm).
"""
from __future__ import annotations

import math
import os
import resource
import time
from dataclasses import dataclass

import numpy as np

from ..meshing import repair
from ..meshing.extract import edge_keys, march_blocks, weld_blocks
from ..meshing.sampling import Grid, flood_subblocks, seed_subblocks, subblocks_per_axis

__all__ = ["BrickSpec", "seed_task", "brick_task", "simplify_locked", "new_seeds", "stitch", "Stitched",
           "bricks_of", "lines_per_axis", "LINES_PER_TASK"]

#: seed lines per seed task (about 10 us each at 512, a few tens at 4096)
LINES_PER_TASK = 40000
#: a brick piece under this many faces is not simplified (too little to gain)
MIN_SIMPLIFY_FACES = 200


@dataclass(frozen=True)
class BrickSpec:
    """What every task of a bricked mesh job shares.

    lo (3,) scene units, h (scene units per cell), n (cells per side): the grid; P: the
    packed Julia parameters (:mod:`qjulia.fractal.params`); level: the iso-level, scene
    units; bs: block size in cells; brick: cells per brick side (a multiple of bs);
    step_scale, near, spacing: the seed-line march (:func:`qjulia.meshing.sampling.sample_sparse`);
    backend: "numba" or "scalar"; tolerance_mm: the simplification bound in mm, both ways
    (None: no simplification); skip_above: skip simplification when the error model predicts
    more than this fraction of the faces; k_mm: mm per scene unit for the simplifier;
    line_parts: how many seed tasks share the lines.
    """
    lo: tuple
    h: float
    n: int
    P: tuple
    level: float
    bs: int
    brick: int
    step_scale: float = 0.5
    near: float = 2.0
    spacing: int | None = None
    backend: str = "numba"
    tolerance_mm: float | None = None
    skip_above: float = 1.0
    k_mm: float = 1.0
    line_parts: int = 1

    def __post_init__(self):
        if self.brick % self.bs or self.brick < self.bs:
            raise ValueError(f"brick must be a positive multiple of the block size {self.bs}, got {self.brick}")

    @property
    def grid(self) -> Grid:
        return Grid(np.asarray(self.lo, np.float64), float(self.h), int(self.n))

    @property
    def params(self) -> np.ndarray:
        return np.asarray(self.P, np.float64)

    @property
    def ns(self) -> int:
        """Sub-blocks per grid axis."""
        return subblocks_per_axis(self.n, self.bs)

    @property
    def per(self) -> int:
        """Sub-blocks per brick side."""
        return self.brick // (self.bs // 2)

    @property
    def bricks_per_axis(self) -> int:
        return -(-self.ns // self.per)

    def box(self, index) -> tuple[np.ndarray, np.ndarray]:
        """Sub-block box (lo, hi exclusive) of the brick at index (3,) ints."""
        lo = np.asarray(index, np.int64) * self.per
        return lo, np.minimum(lo + self.per, self.ns)

    def flat(self, index) -> int:
        b = self.bricks_per_axis
        i, j, k = (int(x) for x in index)
        return (i * b + j) * b + k


def bricks_of(spec: BrickSpec, keys: np.ndarray) -> np.ndarray:
    """Flat brick index (K,) int64 of each sub-block key (K,) int64."""
    ns, per, b = spec.ns, spec.per, spec.bricks_per_axis
    c = np.stack([keys // (ns * ns), (keys // ns) % ns, keys % ns], axis=1) // per
    return (c[:, 0] * b + c[:, 1]) * b + c[:, 2]


def seed_task(spec: BrickSpec, part: int) -> dict:
    """Part `part` of spec.line_parts of the global seed lines: {keys (K,) int64 sorted
    sub-block keys, evals: DE evaluations, box (2, 3) int64 lo/hi grid indices of the sign
    changes found (hi < lo: none)}."""
    keys, evals, box = seed_subblocks(spec.grid, spec.params, spec.level, bs=spec.bs, step_scale=spec.step_scale,
                                      near=spec.near, spacing=spec.spacing, backend=spec.backend,
                                      part=(int(part), spec.line_parts))
    b = np.stack(box) if box is not None else np.array([[1, 1, 1], [0, 0, 0]], np.int64)
    return {"keys": keys, "evals": np.int64(evals), "box": b}


def _subblock_keys(spec: BrickSpec, origins: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Keys of the active sub-blocks of blocks at origins (K, 3), active (K, 2, 2, 2)."""
    off = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], np.int64)
    sub = (origins // (spec.bs // 2))[:, None, :] + off[None]
    s = sub[active.reshape(-1, 8)]
    ns = spec.ns
    return (s[:, 0] * ns + s[:, 1]) * ns + s[:, 2]


def brick_task(spec: BrickSpec, index: tuple, seeds: np.ndarray) -> dict:
    """Flood, mesh, clean and simplify one brick from its seeds (module docs, step 2).

    Returns a dict: vertices (V, 3) float64 scene units, faces (F, 3) int32 (outward),
    locked (L,) int32 indices of the vertices on the brick's boundary planes (never moved by
    the simplifier) and keys (L,) int64 their grid-edge keys, face_piece (F,) int32 the
    brick-local connected component of each face, piece_faces / piece_area2 / piece_vol6
    (C,) raw face counts, twice the areas and six times the signed volumes of those
    components (scene units), outgoing (K,) int64 sub-block keys outside the brick the
    flood reached, visited (M,) int64 the visited sub-blocks of the brick's boundary layer,
    and scalars: raw_faces, degenerate, noncap (raw vertices off the grid's outer cap
    layer), de_evals, evaluated / active sub-blocks, simplified (bool), hausdorff (2,)
    measured mm both ways (raw -> simplified, simplified -> raw), seconds.
    """
    t0 = time.perf_counter()
    grid = spec.grid
    lo, hi = spec.box(index)
    sf, out = flood_subblocks(grid, spec.params, spec.level, np.asarray(seeds, np.int64), bs=spec.bs,
                              box=(lo, hi), backend=spec.backend)
    vkeys = _subblock_keys(spec, sf.origins, sf.active)
    ns = spec.ns
    vs = np.stack([vkeys // (ns * ns), (vkeys // ns) % ns, vkeys % ns], axis=1)
    rim = np.any((vs == lo) | (vs == hi - 1), axis=1)
    res = {"outgoing": out, "visited": np.sort(vkeys[rim]), "de_evals": np.int64(sf.stats["de_evals"]),
           "evaluated": np.int64(sf.stats["evaluated_subblocks"]), "active": np.int64(sf.stats["active_subblocks"])}
    vb, fb, bd = march_blocks(sf.origins, sf.values, active=sf.active)
    del sf
    vi, fi = weld_blocks(vb, fb, bd, grid.n)
    del vb, fb, bd
    noncap = int((~np.any((vi < 1.0) | (vi > grid.n - 1.0), axis=1)).sum()) if fi.shape[0] else 0
    cells_lo, cells_hi = lo * (spec.bs // 2), hi * (spec.bs // 2)
    on_rim = np.any((vi == cells_lo) | (vi == cells_hi), axis=1)
    key_all = np.zeros(vi.shape[0], np.int64)
    key_all[on_rim] = edge_keys(vi[on_rim], grid.n)
    v = vi * grid.h
    v += grid.lo
    f = fi
    # degenerate faces (repeated vertex or zero area) go, as repair.clean drops them
    area2, vol6 = repair.face_geometry(v, f)
    bad = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2]) | (area2 == 0)
    if bad.any():
        f, area2, vol6 = f[~bad], area2[~bad], vol6[~bad]
    used = np.zeros(v.shape[0], bool)
    used[f.ravel()] = True
    remap = (np.cumsum(used) - 1).astype(np.int32)
    v, f, on_rim, key_all = v[used], remap[f], on_rim[used], key_all[used]
    if f.shape[0]:
        piece = repair.face_components(v, f).astype(np.int32)
        _, piece = np.unique(piece, return_inverse=True)
        piece = piece.astype(np.int32)
    else:
        piece = np.zeros(0, np.int32)
    npc = int(piece.max(initial=-1)) + 1
    res.update(raw_faces=np.int64(f.shape[0]), degenerate=np.int64(bad.sum()), noncap=np.int64(noncap),
               piece_faces=np.bincount(piece, minlength=npc).astype(np.int64),
               piece_area2=np.bincount(piece, weights=area2, minlength=npc),
               piece_vol6=np.bincount(piece, weights=vol6, minlength=npc))
    simplified, haus = False, np.zeros(2)
    if spec.tolerance_mm is not None and f.shape[0] >= MIN_SIMPLIFY_FACES:
        k = spec.k_mm
        vs_mm, fs, src, info = simplify_locked(v * k, f, on_rim, spec.tolerance_mm, voxel=grid.h * k,
                                               skip_above=spec.skip_above)
        if info["simplified"]:
            # every vertex's piece (a vertex need not be the first corner of any face: labelling
            # by first corners only left the others in piece 0, so a small piece's faces could
            # stay with the big one or the big one's go with a dropped piece: open edges)
            vpiece = np.full(v.shape[0], -1, np.int32)
            vpiece[f] = piece[:, None]
            piece = vpiece[src[fs[:, 0]]]
            vs = vs_mm / k
            on_rim, key_all = on_rim[src], key_all[src]
            vs[on_rim] = v[src[on_rim]]          # locked: the raw positions, bit for bit
            v, f, simplified, haus = vs, fs, True, np.asarray(info["hausdorff"], np.float64)
    locked = np.flatnonzero(on_rim).astype(np.int32)
    res.update(vertices=v, faces=np.ascontiguousarray(f, np.int32), locked=locked, keys=key_all[locked],
               face_piece=piece.astype(np.int32), simplified=np.bool_(simplified), hausdorff=haus,
               seconds=np.float64(time.perf_counter() - t0), pid=np.int64(os.getpid()),
               peak_rss_mb=np.float64(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))
    return res


def simplify_locked(vertices: np.ndarray, faces: np.ndarray, locked: np.ndarray, tolerance: float, *,
                    voxel: float = 1.0, skip_above: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Simplify an open mesh piece within tolerance of itself, both ways, its locked vertices
    kept: THE simplification of a brick (one place to change the engine).

    vertices (V, 3) float64 and tolerance in the same units (mm here); faces (F, 3) int32
    outward; locked (V,) bool: vertices that must stay where they are (a brick's boundary:
    its neighbour holds the same vertices). voxel: the grid spacing in those units (for the
    error model :func:`qjulia.meshing.repair.predict_faces`).

    Returns (vertices (V', 3) float64, faces (F', 3) int32, source (V',) int64: the input
    vertex each output vertex was, info). Every locked vertex is in the output with its input
    position. info: simplified (bool: False returns the input itself), passes, faces (per
    pass), hausdorff [input -> output, output -> input] of the accepted pass (0 when not
    simplified), skipped (why not, when the model predicts too little gain).

    Engine (the stand-in until a simplifier with locked vertices lands): pymeshlab's quadric
    collapse on the faces that touch no locked vertex (its selection mode keeps the vertices
    of unselected faces in place, so a ring of raw faces stays along the locked boundary),
    the face target from the error model, the error measured both ways
    (:func:`qjulia.meshing.repair.distances`); over the bound, a second pass at the face
    count the first pass's measured error suggests (error ~ 1 / faces, 25 % margin), and
    failing that the input is kept. A result is accepted only when it keeps every open
    (boundary) edge exactly, the same vertices in the same direction (the seam the neighbour
    stitches to), and adds no non-manifold, misoriented or degenerate edge
    (:func:`repair.check_mesh`).
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int32)
    locked = np.asarray(locked, bool)
    nf = int(f.shape[0])
    ident = np.arange(v.shape[0], dtype=np.int64)
    info = {"simplified": False, "passes": 0, "faces": [], "hausdorff": [0.0, 0.0]}
    protect = locked[f].any(axis=1)
    free = nf - int(protect.sum())
    e_vox = tolerance / voxel
    target = int(protect.sum()) + min(repair.predict_faces(free, e_vox), int(repair.MAX_PASS1 * free))
    if free < MIN_SIMPLIFY_FACES or target > skip_above * nf:
        info["skipped"] = f"the error model predicts {target} of {nf} faces for {e_vox:.3g} voxels"
        return v, f, ident, info
    before = repair.check_mesh(v, f, components=0)
    open_in = _open_edges(f, v.shape[0])
    for _ in range(2):
        vs, fs, src = repair.simplify(v, f, target, protect=protect, source=True)
        d_raw, _, d_pts = repair.distances(v, f, vs, fs)
        err = [float(d_raw.max(initial=0.0)), float(d_pts.max(initial=0.0))]
        info["passes"] += 1
        info["faces"].append(int(fs.shape[0]))
        if max(err) <= tolerance and fs.shape[0] < nf:
            chk = repair.check_mesh(vs, fs, components=0)
            if (chk.boundary_edges == before.boundary_edges and chk.nonmanifold_edges == 0
                    and chk.misoriented_edges == 0 and chk.degenerate_faces == 0
                    and np.isin(np.flatnonzero(locked), src).all()
                    and np.array_equal(_open_edges(src[fs], v.shape[0]), open_in)):
                info.update(simplified=True, hausdorff=err)
                return vs, fs, src, info
            break
        target = int(fs.shape[0] * max(err) / tolerance * 1.25)
        if target > repair.MAX_PASS2 * nf:
            break
    return v, f, ident, info


def _open_edges(faces: np.ndarray, nv: int) -> np.ndarray:
    """Sorted int64 keys a * nv + b of the directed edges (a, b) of faces (F, 3) whose reverse
    is missing: a brick piece's open boundary, which its neighbour's must match exactly."""
    f = np.asarray(faces, np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    fwd = a * nv + b
    return np.sort(fwd[~np.isin(b * nv + a, fwd)])


def new_seeds(spec: BrickSpec, outgoing: np.ndarray, visited: dict) -> dict:
    """The seeds of the next round: {flat brick index: sorted int64 keys} of the outgoing
    sub-block keys (K,) that their brick has not visited (visited: {flat brick index: set of
    visited boundary-layer keys so far}; a key handed across a face always lies in the
    receiving brick's boundary layer)."""
    out = {}
    if outgoing.size == 0:
        return out
    keys = np.unique(outgoing)
    fb = bricks_of(spec, keys)
    order = np.argsort(fb, kind="stable")
    keys, fb = keys[order], fb[order]
    cut = np.flatnonzero(np.r_[True, fb[1:] != fb[:-1], True])
    for a, b in zip(cut[:-1], cut[1:]):
        seen = visited.get(int(fb[a]))
        ks = keys[a:b] if not seen else keys[a:b][~np.isin(keys[a:b], np.fromiter(seen, np.int64, len(seen)))]
        if ks.size:
            out[int(fb[a])] = ks
    return out


@dataclass
class Stitched:
    """The stitched mesh: vertices (V, 3) float64 scene units, faces (F, 3) int32 outward,
    and what cleaning measured over all bricks: degenerate_removed, kept / dropped
    components, sizes (raw faces of the kept components, largest first), area and volume
    of the kept raw faces (scene units), bodies / voids (components of positive / negative
    raw volume), raw_faces (of the kept components), seam_vertices (locked vertices merged), voids_dropped
    (cavities of the kept pieces filled by voids=False)."""
    vertices: np.ndarray
    faces: np.ndarray
    degenerate_removed: int
    kept: int
    dropped: int
    sizes: list
    area: float
    volume: float
    bodies: int
    voids: int
    raw_faces: int
    seam_vertices: int
    voids_dropped: int = 0


def stitch(parts: list[dict], *, keep: str = "all", min_faces: int = 0, voids: bool = True) -> Stitched:
    """Join brick results (in a fixed order: the output's order follows it) into one mesh.

    Locked vertices with the same grid-edge key are one vertex (the first copy's position;
    the copies are equal up to scikit-image's float32 rounding). Components are the brick
    pieces joined through shared vertices; like :func:`qjulia.meshing.repair.clean` (faces
    sharing a vertex are connected), keep "largest" keeps the component with the most raw
    faces, "all" those with at least min_faces raw faces (the largest if none has);
    a cavity (negative raw volume) goes with the piece around it, and voids=False fills
    every cavity of a kept piece, as clean does (repair.select_components). Faces
    are wound outward (all flipped when the kept raw volume is negative)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    degenerate = int(sum(int(p["degenerate"]) for p in parts))
    parts = [p for p in parts if p["faces"].shape[0]]
    if not parts:
        return Stitched(np.zeros((0, 3)), np.zeros((0, 3), np.int32), degenerate, 0, 0, [], 0.0, 0.0, 0, 0, 0, 0)
    nv = np.cumsum([0] + [p["vertices"].shape[0] for p in parts])
    npc = np.cumsum([0] + [p["piece_faces"].shape[0] for p in parts])
    # every locked vertex: its key, its global index, its piece
    keys = np.concatenate([p["keys"] for p in parts])
    gidx = np.concatenate([p["locked"].astype(np.int64) + nv[i] for i, p in enumerate(parts)])
    gpiece = []
    for i, p in enumerate(parts):
        vp = np.zeros(p["vertices"].shape[0], np.int64)
        vp[p["faces"][:, 0]] = p["face_piece"]
        vp[p["faces"][:, 1]] = p["face_piece"]
        vp[p["faces"][:, 2]] = p["face_piece"]
        gpiece.append(vp[p["locked"]] + npc[i])
    gpiece = np.concatenate(gpiece) if gpiece else np.zeros(0, np.int64)
    order = np.argsort(keys, kind="stable")
    ks = keys[order]
    first = np.r_[True, ks[1:] != ks[:-1]] if ks.size else np.zeros(0, bool)   # one brick: no seam
    rep = gidx[order][np.maximum.accumulate(np.where(first, np.arange(ks.size), 0))]
    remap = np.arange(nv[-1], dtype=np.int64)
    remap[gidx[order]] = rep
    # pieces joined through shared vertices
    same = ~first
    pa, pb = gpiece[order][np.flatnonzero(same) - 1], gpiece[order][same]
    g = coo_matrix((np.ones(pa.size, np.int8), (pa, pb)), shape=(npc[-1], npc[-1]))
    _, comp = connected_components(g, directed=False)
    pf = np.concatenate([p["piece_faces"] for p in parts]).astype(np.float64)
    pa2 = np.concatenate([p["piece_area2"] for p in parts])
    pv6 = np.concatenate([p["piece_vol6"] for p in parts])
    counts = np.bincount(comp, weights=pf).astype(np.int64)
    area_c = np.bincount(comp, weights=pa2)
    vol_c = np.bincount(comp, weights=pv6)
    verts = np.concatenate([p["vertices"] for p in parts])

    def enclosed(cav, dropped):   # the cavities inside a dropped piece go with it (see repair.clean)
        fa = np.concatenate([remap[p["faces"].astype(np.int64) + nv[i]] for i, p in enumerate(parts)])
        la = np.concatenate([comp[p["face_piece"] + npc[i]] for i, p in enumerate(parts)])
        return repair.cavities_in(verts, fa, la)(cav, dropped)
    good, n_void_drop = repair.select_components(counts, vol_c, keep=keep, min_faces=min_faces, voids=voids,
                                                 enclosed=enclosed)
    is_good = np.zeros(counts.size, bool)
    is_good[good] = True
    faces = np.concatenate([remap[p["faces"].astype(np.int64) + nv[i]][is_good[comp[p["face_piece"] + npc[i]]]]
                            for i, p in enumerate(parts)])
    used = np.zeros(verts.shape[0], bool)
    used[faces.ravel()] = True
    cm = (np.cumsum(used) - 1).astype(np.int32)
    verts, faces = verts[used], cm[faces]
    volume = float(vol_c[good].sum() / 6.0)
    if volume < 0:   # marching cubes winds outward; a negative volume means it did not
        faces = np.ascontiguousarray(faces[:, ::-1])
    return Stitched(verts, np.ascontiguousarray(faces, np.int32), degenerate,
                    int(good.size), int(counts.size - good.size), sorted((int(c) for c in counts[good]), reverse=True),
                    float(area_c[good].sum() / 2.0), abs(volume), int((vol_c > 0).sum()), int((vol_c < 0).sum()),
                    int(counts[good].sum()), int(same.sum()), n_void_drop)


def lines_per_axis(n: int, spacing: int) -> int:
    """Seed lines along each axis of a grid of n cells at spacing samples."""
    return max(0, math.ceil(n / spacing) - 1) ** 2
