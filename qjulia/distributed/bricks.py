"""Bricked meshing: the tasks of an out-of-core mesh job, and how their results fit together.

The grid of n cells (blocks of bs cells, sub-blocks of bs/2, see
:mod:`qjulia.meshing.sampling`) is cut into bricks of ``brick`` cells per side (a multiple
of bs). A job runs

1. **seed tasks** (:func:`seed_task`): parts of the global seed-line set, each line marched
   from index 0 to n exactly as one process marches it (a line restricted to a brick would
   jump differently and find other sign changes), giving the seed sub-blocks; the driver
   hands each brick the seeds inside it;
2. **brick tasks** (:func:`brick_task`): the stage functions of the in-process job
   (:mod:`qjulia.meshing.stages`) with the brick's inputs: sample (``sample_field``, the flood
   fill from a brick's seeds restricted to the brick; its samples reach one sample layer into
   the next brick, the far faces of its blocks), extract (``march_field``, marching cubes on
   global grid indices), weld (``weld_field``), clean (``pieces``: the degenerate faces
   removed, the components labelled; they are chosen at the stitch), and simplify
   (``simplify_locked``: to the tolerance with the project's QEM, :func:`simplify_piece`) with
   the brick's boundary and a band along its interior faces locked (the seam pass simplifies
   the bands once both sides are in). The flood cannot see past the brick: a surface piece
   seeded in one brick that continues into a neighbour whose own seeds miss it is handed on. A brick
   reports the sub-blocks across its faces that its flood reached (``outgoing``) and the
   sub-blocks of its own boundary layer it visited, and the driver runs follow-up rounds of
   brick tasks with the new seeds until none is new (:func:`new_seeds`). The union of the
   floods is the single-process flood exactly (the flood visits the closure of its seeds);
   each sample comes from its global index, so the values agree bit for bit;
3. **stitching** (:func:`stitch`) by the global grid-edge keys of the locked vertices
   (the exact welding of :func:`qjulia.meshing.extract.edge_keys`), the components
   selected by their raw face counts over all bricks as one process selects them;
4. **the seam pass** (:func:`seam_pass`, once every brick is in): the raw bands along the
   seams and their ring, cut into cubes of one brick edge around the brick corners, each a
   :func:`seam_task` (the same QEM, measured against the bricks' raw faces there), then a
   second round of cubes on the cuts between the first ones; the driver only cuts and
   merges, so the stitched mesh has about the faces of one process at the same tolerance.

With a minimum thickness the rounds only flood (``spec.survey``), then a :func:`thin_task`
per brick measures the chords of the vertices it owns on the raw mesh of the brick and a
halo, and a :func:`thick_task` per brick meshes the field's smooth union with the balls
around the job's thin-core points on its own cubes, then cleans and simplifies as above
(:func:`qjulia.distributed.meshjob.thicken_bricks`).

Every task is a pure function of (spec, brick, seeds): deterministic, retry-safe and
runnable without Dask. Results are dicts of numpy arrays (cacheable with
:func:`qjulia.distributed.cache.pack_arrays`).

Units: grid index coordinates inside a task, scene units in its result; the simplifier runs
in millimetres at ``spec.k_mm`` mm per scene unit (the tolerance is in mm). No task loads
pymeshlab (it stays an opt-in engine of the single-process job).
"""
from __future__ import annotations

import math
import os
import resource
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np

from ..meshing import repair
from ..meshing.extract import edge_keys
from ..meshing.sampling import Grid, SparseField, seed_subblocks, subblocks_per_axis
from ..meshing.stages.clean import pieces
from ..meshing.stages.extract import march_field
from ..meshing.stages.sample import sample_field
from ..meshing.stages.simplify import (MAX_SLABS, MIN_SIMPLIFY_FACES, PIECE_SLAB_FACES, _open_edges,  # noqa: F401
                                       simplify_locked, simplify_piece)
from ..meshing.stages.types import Sampled
from ..meshing.stages.weld import weld_field

__all__ = ["BrickSpec", "seed_task", "brick_task", "thin_task", "thick_task", "new_seeds", "stitch", "Stitched",
           "bricks_of", "lines_per_axis", "LINES_PER_TASK", "simplify_piece", "seam_pass", "seam_task"]

#: seed lines per seed task (about 10 us each at 512, a few tens at 4096)
LINES_PER_TASK = 40000
#: a brick leaves the vertices within this many voxels of its interior faces raw (locked):
#: the seam pass simplifies that band once both sides are in (:func:`seam_pass`)
SEAM_BAND_VOX = 2.0
#: a brick returns the raw faces the seam pass may replace (those collapsed into its faces
#: that touch the band or the band's ring) and this many rings of raw faces around them:
#: the surface the seam pass measures its error against
SEAM_REF_RINGS = 2
#: the seam pass's rounds (:func:`seam_pass`): the seam zone cut into cubes of one brick edge
#: with boundaries at (a + offset) * brick; 0.5: centred on the brick corners (a cube holds the
#: three seam planes through a corner; the cuts between cubes cross the bands), then 0.25: cubes
#: a quarter brick off that hold the first round's cuts (SEAM_CUT_RINGS rings of faces around
#: them) and cross them in turn
SEAM_ROUNDS = (0.5, 0.25)
SEAM_CUT_RINGS = 3
#: the second round runs only where its faces are at least this share of the mesh (small
#: bricks: classic 128 in bricks of 32, 47 %, 12 % fewer faces; at 384 in bricks of 64 the
#: cuts hold 8.7 % of the faces and a second round would take 1.7 % of them for a third of
#: the pass's work)
SEAM_CUT_SHARE = 0.15
#: a seam cube under this many faces is left as it is
SEAM_MIN_FACES = 16
#: the CPU seconds of a seam task: SEAM_S_PER_TASK, SEAM_S_PER_FACE per face of its cube and
#: SEAM_S_PER_REF per raw reference face (fitted on classic at 384 in bricks of 64: 63 cubes of
#: 27 to 11.9 k faces, 0.004 to 0.17 s, warm): what a cluster bundles short tasks by
SEAM_S_PER_TASK = 1.5e-3
SEAM_S_PER_FACE = 1.13e-5
SEAM_S_PER_REF = 5e-7
#: faces of the seam zone longer than this many voxels stay as they are (the bricks' few long
#: simplified faces next to the bands: a cube's reach past its boundaries is its longest face)
SEAM_MAX_EDGE_VOX = 6.0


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
    line_parts: how many seed tasks share the lines; seam_band: keep the SEAM_BAND_VOX band
    along interior faces raw for the seam pass (False: only the boundary planes are locked, as
    for the face-target probes of :func:`qjulia.distributed.meshjob.target_tolerance`);
    survey: brick tasks stop after the flood and return its active sub-block keys (the
    first pass of a thickened job, :func:`thin_task`).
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
    seam_band: bool = True
    survey: bool = False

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
        """Flat brick index of the brick at index (3,) ints (the inverse of :meth:`index`)."""
        b = self.bricks_per_axis
        i, j, k = (int(x) for x in index)
        return (i * b + j) * b + k

    def index(self, flat: int) -> tuple[int, int, int]:
        """Brick index (i, j, k) ints of the flat brick index flat (the inverse of :meth:`flat`)."""
        b, flat = self.bricks_per_axis, int(flat)
        return flat // (b * b), (flat // b) % b, flat % b


def bricks_of(spec: BrickSpec, keys: np.ndarray) -> np.ndarray:
    """Flat brick index (K,) int64 of each sub-block key (K,) int64."""
    ns, per, b = spec.ns, spec.per, spec.bricks_per_axis
    c = _keys_to_subs(spec, keys) // per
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
    """Flood, mesh, clean and simplify one brick from its seeds (module docs, step 2): the
    stage functions sample_field, march_field, weld_field, pieces and simplify_locked of
    :mod:`qjulia.meshing.stages`.

    Returns a dict: vertices (V, 3) float64 scene units, faces (F, 3) int32 (outward),
    locked (L,) int32 indices of the vertices on the brick's boundary planes (never moved by
    the simplifier) and keys (L,) int64 their grid-edge keys, face_piece (F,) int32 the
    brick-local connected component of each face, piece_faces / piece_area2 / piece_vol6
    (C,) raw face counts, twice the areas and six times the signed volumes of those
    components (scene units), outgoing (K,) int64 sub-block keys outside the brick the
    flood reached, visited (M,) int64 the visited sub-blocks of the brick's boundary layer,
    band (B,) int32 the vertices left raw within SEAM_BAND_VOX of an interior face (for the
    seam pass), with a tolerance ref_vertices (R, 3) float64 scene units / ref_faces (G, 3)
    int32 / ref_piece (G,) int32 the raw faces the seam pass may replace and measures
    against (SEAM_REF_RINGS rings more), and scalars: seeds, raw_faces, degenerate, noncap
    (raw vertices off the grid's outer cap layer), de_evals, evaluated / active sub-blocks,
    simplified (bool), hausdorff (2,) measured mm both ways (raw -> simplified,
    simplified -> raw), seconds (wall), cpu_seconds (this process's CPU time: the cost
    whatever else loads the machine), pid, peak_rss_mb. With spec.survey only the flood's:
    outgoing, visited, de_evals, seeds, evaluated, active, active_keys (A,) int64 sorted (the
    active sub-blocks), seconds, cpu_seconds, pid, peak_rss_mb.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    grid = spec.grid
    lo, hi = spec.box(index)
    sampled = sample_field(grid, spec.params, spec.level, bs=spec.bs, seeds=seeds, box=(lo, hi), backend=spec.backend)
    sf, out = sampled.sparse, sampled.outgoing
    vkeys = _subblock_keys(spec, sf.origins, sf.active)
    vs = _keys_to_subs(spec, vkeys)
    rim = np.any((vs == lo) | (vs == hi - 1), axis=1)
    res = {"outgoing": out, "visited": np.sort(vkeys[rim]), "de_evals": np.int64(sf.stats["de_evals"]),
           "seeds": np.int64(np.asarray(seeds).size),
           "evaluated": np.int64(sf.stats["evaluated_subblocks"]), "active": np.int64(sf.stats["active_subblocks"])}
    if spec.survey:
        res.update(active_keys=np.sort(vkeys), seconds=np.float64(time.perf_counter() - t0),
                   cpu_seconds=np.float64(time.process_time() - c0), pid=np.int64(os.getpid()),
                   peak_rss_mb=np.float64(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))
        return res
    del sf
    return _mesh_brick(spec, lo, hi, sampled, res, t0, c0)


def _mesh_brick(spec: BrickSpec, lo: np.ndarray, hi: np.ndarray, sampled: Sampled, res: dict, t0: float,
                c0: float) -> dict:
    """The brick task after its field is sampled (sampled: the sparse field of the brick with
    sub-block box lo, hi): the stages extract (marching cubes), weld, clean (its pieces, chosen
    at the stitch) and simplify (seams locked) of :mod:`qjulia.meshing.stages`; res gets the
    result keys (:func:`brick_task`). t0, c0: the task's start (wall and CPU clocks)."""
    grid = spec.grid
    blocks = march_field(sampled)
    raw = weld_field(blocks, grid.n)
    # the vertices on the brick's boundary planes and their grid-edge keys (what the stitch joins)
    vi = raw.vertices
    cells_lo, cells_hi = lo * (spec.bs // 2), hi * (spec.bs // 2)
    on_rim = np.any((vi == cells_lo) | (vi == cells_hi), axis=1)
    key_all = np.zeros(vi.shape[0], np.int64)
    key_all[on_rim] = edge_keys(vi[on_rim], grid.n)
    del vi
    pc = pieces(raw, grid)
    v, f, piece = pc.vertices, pc.faces, pc.piece
    on_rim, key_all = on_rim[pc.source], key_all[pc.source]
    res.update(raw_faces=np.int64(f.shape[0]), degenerate=np.int64(pc.degenerate), noncap=np.int64(pc.noncap),
               piece_faces=pc.piece_faces, piece_area2=pc.piece_area2, piece_vol6=pc.piece_vol6)
    del pc
    simplified, haus = False, np.zeros(2)
    band = np.zeros(v.shape[0], bool)
    if spec.tolerance_mm is not None and f.shape[0] >= MIN_SIMPLIFY_FACES:
        # the band along the brick's interior faces stays raw (locked) for the seam pass,
        # and the raw faces near those faces come back for it to measure against
        gi = (v - grid.lo) / grid.h
        dist = np.full(v.shape[0], np.inf)
        for a in range(3):
            if cells_lo[a] > 0:
                np.minimum(dist, np.abs(gi[:, a] - cells_lo[a]), out=dist)
            if cells_hi[a] < grid.n:
                np.minimum(dist, np.abs(cells_hi[a] - gi[:, a]), out=dist)
        band = dist < SEAM_BAND_VOX if spec.seam_band else np.zeros(v.shape[0], bool)
        del gi, dist
        piece_raw = piece
        vs, fs, src, info = simplify_locked(v, f, spec.tolerance_mm, k_mm=spec.k_mm, locked=band | on_rim)
        if info["simplified"]:
            # every vertex's piece (a vertex need not be the first corner of any face: labelling
            # by first corners only left the others in piece 0, so a small piece's faces could
            # stay with the big one or the big one's go with a dropped piece: open edges)
            vpiece = np.full(v.shape[0], -1, np.int32)
            vpiece[f] = piece[:, None]
            piece = vpiece[src[fs[:, 0]]]
            on_rim, key_all, band = on_rim[src], key_all[src], band[src]
            vmap = info["vertex_map"]
        else:
            vmap = np.arange(v.shape[0])
        # the raw surface the seam pass may replace: the raw faces collapsed into a face of
        # the seam piece (the faces touching the band or its ring), and SEAM_REF_RINGS more
        free = band.copy()
        free[fs[free[fs].any(axis=1)].ravel()] = True
        sverts = np.zeros(vs.shape[0], bool)
        sverts[fs[free[fs].any(axis=1)].ravel()] = True
        refv = sverts[vmap]
        for _ in range(SEAM_REF_RINGS):
            refv[f[refv[f].any(axis=1)].ravel()] = True
        refm = refv[f].any(axis=1)
        ru, rinv = np.unique(f[refm], return_inverse=True)
        res.update(ref_vertices=v[ru], ref_faces=rinv.reshape(-1, 3).astype(np.int32),
                   ref_piece=piece_raw[refm].astype(np.int32))
        del refv, refm, ru, rinv, sverts, free
        if info["simplified"]:
            v, f, simplified, haus = vs, fs, True, np.asarray(info["hausdorff"], np.float64)
    locked = np.flatnonzero(on_rim).astype(np.int32)
    res.update(vertices=v, faces=np.ascontiguousarray(f, np.int32), locked=locked, keys=key_all[locked],
               band=np.flatnonzero(band).astype(np.int32),
               face_piece=piece.astype(np.int32), simplified=np.bool_(simplified), hausdorff=haus,
               seconds=np.float64(time.perf_counter() - t0), cpu_seconds=np.float64(time.process_time() - c0),
               pid=np.int64(os.getpid()),
               peak_rss_mb=np.float64(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))
    return res


def probe_task(spec: BrickSpec, index: tuple, seeds: np.ndarray, tolerances: tuple) -> list[dict]:
    """The face-target probe of one brick (:func:`qjulia.distributed.meshjob.target_tolerance`):
    the brick task's flood and meshing once (spec with no tolerance and no seam band), then
    its simplification (:func:`simplify_piece`, only the boundary planes locked) at each of
    tolerances (mm). Returns one dict per tolerance with the brick task's vertices (V, 3)
    float64 scene units, faces (F, 3) int32, locked (L,) int32 and piece_area2 (C,) float64
    at that tolerance (what :func:`brick_task` with spec.tolerance_mm set to it returns)."""
    raw = brick_task(BrickSpec(**{**spec.__dict__, "tolerance_mm": None, "seam_band": False}), index, seeds)
    v, f = raw["vertices"], raw["faces"]
    on_rim = np.zeros(v.shape[0], bool)
    on_rim[raw["locked"]] = True
    out = []
    for t in tolerances:
        r = {"vertices": v, "faces": f, "locked": raw["locked"], "piece_area2": raw["piece_area2"]}
        if f.shape[0] >= MIN_SIMPLIFY_FACES:
            vs, fs, src, info = simplify_locked(v, f, t, k_mm=spec.k_mm, locked=on_rim)
            if info["simplified"]:
                r.update(vertices=vs, faces=np.ascontiguousarray(fs, np.int32),
                         locked=np.flatnonzero(on_rim[src]).astype(np.int32))
        out.append(r)
    return out


def _keys_to_subs(spec: BrickSpec, keys: np.ndarray) -> np.ndarray:
    """Sub-block indices (K, 3) int64 of sub-block keys (K,) int64."""
    ns = spec.ns
    k = np.asarray(keys, np.int64)
    return np.stack([k // (ns * ns), (k // ns) % ns, k % ns], axis=1)


def thin_task(spec: BrickSpec, index: tuple, keys: np.ndarray, upto: float, *, keep: str = "all",
              min_faces: int = 0, voids: bool = False) -> dict:
    """The thin vertices of one brick, measured on the raw mesh of the brick and a halo around
    it (the first step of thickening in bricks, :func:`qjulia.meshing.thickening.thicken_thin`'s
    wall thickness there): keys (K,) int64 the active sub-blocks of the brick's box and its
    halo (every brick's survey, :attr:`BrickSpec.survey`), which must reach past the brick
    by the longest chord that counts (upto, scene units) plus the reach of the balls
    around the core points that can touch the brick's samples. The field is evaluated there
    (:func:`qjulia.meshing.thickening.field_on_subs`, a function of the global sample index),
    marched and welded; the closed pieces that the one-process clean drops before thickening
    are dropped (repair.select_components: bodies under min_faces faces with keep "all", the
    cavities inside them, every cavity unless voids; no keep-largest fallback: a piece
    crossing the halo's edge is kept, as a body that reaches that far is); the wall
    thickness (:func:`qjulia.meshing.printprep.wall_thickness`) is measured at the vertices
    the brick owns (the lower end of their grid edge in its box: each vertex of the grid is
    owned by one brick). Returns vertices / normals (T, 3) float64 scene units and thickness
    (T,) float64 of the owned vertices thinner than upto, box (2, 3) float64 the bounds of
    every owned vertex kept (scene units; lo > hi: none), vol6 (six times the signed volume of
    the owned faces kept), owned (count), halo_faces, seconds, pid, peak_rss_mb."""
    from ..meshing import printprep
    from ..meshing.thickening import field_on_subs
    t0 = time.perf_counter()
    grid = spec.grid
    lo, hi = spec.box(index)
    sb = spec.bs // 2
    empty = {"vertices": np.zeros((0, 3)), "normals": np.zeros((0, 3)), "thickness": np.zeros(0),
             "box": np.array([[np.inf] * 3, [-np.inf] * 3]), "vol6": np.float64(0.0), "owned": np.int64(0),
             "halo_faces": np.int64(0)}
    subs = np.unique(_keys_to_subs(spec, keys), axis=0)
    res = dict(empty)
    if subs.shape[0]:
        _, origins, values, active = field_on_subs(grid, spec.params, spec.level, spec.bs, subs)
        blocks = march_field(_sampled(spec, origins, values, active))
        del origins, values, active
        raw = weld_field(blocks, grid.n)
        vi, f = raw.vertices, np.asarray(raw.faces, np.int32)
        del raw
        if f.shape[0]:
            v = vi * grid.h + grid.lo
            piece = repair.face_components(v, f)
            _, piece = np.unique(piece, return_inverse=True)
            npc = int(piece.max()) + 1
            _, vol6 = repair.face_geometry(v, f)
            pvol = np.bincount(piece, weights=vol6, minlength=npc)
            # marching cubes winds outward (bodies positive, cavities negative; only the closed
            # pieces' volumes mean anything)
            nv = v.shape[0]
            ends = _open_edges(f, nv)
            openv = np.zeros(nv, bool)
            openv[ends // nv] = True
            openv[ends % nv] = True
            open_piece = np.zeros(npc, bool)
            open_piece[piece[openv[f].any(axis=1)]] = True
            counts = np.bincount(piece, minlength=npc)
            # the closed pieces go through clean's rule (repair.select_components: a cavity
            # inside a dropped body goes with it); the open ones, crossing the halo's edge, stay.
            # Its "largest" and its fallback (the largest body when none has min_faces) are
            # choices over the whole job that a halo cannot make: every closed body stays with
            # "largest", and one more body of min_faces faces (the rest of the job) keeps the
            # fallback from firing
            cid = np.flatnonzero(~open_piece)
            first = np.full(npc, f.shape[0])
            np.minimum.at(first, piece, np.arange(f.shape[0]))     # each piece's first face

            def enclosed(cav, dropped):
                return repair.winding_numbers(v[f[first[cid[cav]], 0]], v, f[np.isin(piece, cid[dropped])]) > 0.5

            good, _ = repair.select_components(np.r_[counts[cid], min_faces], np.r_[pvol[cid], 0.0],
                                               keep="all", min_faces=min_faces if keep == "all" else 0,
                                               voids=voids, enclosed=enclosed)
            kept = open_piece.copy()
            kept[cid[good[good < cid.size]]] = True
            kf = kept[piece]
            f = f[kf]
            vol6 = vol6[kf]
            cell = np.floor(vi).astype(np.int64)
            own = np.all((cell >= lo * sb) & (cell < hi * sb), axis=1)
            used = np.zeros(nv, bool)
            used[f.ravel()] = True
            own &= used
            fown = own[f[:, 0]]
            res.update(vol6=np.float64(vol6[fown].sum()), owned=np.int64(own.sum()), halo_faces=np.int64(f.shape[0]))
            if own.any():
                at = np.flatnonzero(own)
                n_ = printprep.vertex_normals(v, f)
                t = printprep.wall_thickness(v, f, n_, at=at)
                thin = np.isfinite(t) & (t < upto)
                res.update(vertices=v[at[thin]], normals=n_[at[thin]], thickness=t[thin],
                           box=np.stack([v[at].min(axis=0), v[at].max(axis=0)]))
    res.update(seconds=np.float64(time.perf_counter() - t0), pid=np.int64(os.getpid()),
               peak_rss_mb=np.float64(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))
    return res


def thick_task(spec: BrickSpec, index: tuple, keys: np.ndarray, core: np.ndarray, radius: float) -> dict:
    """A thickened brick: the field on its active sub-blocks keys (K,) int64 (the survey's)
    and those within reach of the core points core (C, 3) scene units (every thin-core point
    of the job within reach of the brick: passing more changes nothing), the smooth union with
    the balls of radius radius (scene units) around them
    (:func:`qjulia.meshing.thickening.thickened_blocks`, inside the brick's box), then the
    brick task's meshing, cleaning and simplification (:func:`brick_task`; its result keys,
    outgoing and visited empty)."""
    from ..meshing.thickening import thickened_blocks
    t0, c0 = time.perf_counter(), time.process_time()
    grid = spec.grid
    lo, hi = spec.box(index)
    subs = np.unique(_keys_to_subs(spec, keys), axis=0)
    origins, values, active, added = thickened_blocks(grid, spec.params, spec.level, spec.bs, subs,
                                                      np.asarray(core, np.float64).reshape(-1, 3), float(radius),
                                                      box=(lo, hi))
    m3 = (spec.bs + 1) ** 3
    res = {"outgoing": np.zeros(0, np.int64), "visited": np.zeros(0, np.int64),
           "de_evals": np.int64(origins.shape[0] * m3), "seeds": np.int64(subs.shape[0]),
           "evaluated": np.int64(int(active.sum())), "active": np.int64(int(active.sum())),
           "added": np.int64(added)}
    return _mesh_brick(spec, lo, hi, _sampled(spec, origins, values, active), res, t0, c0)


def _sampled(spec: BrickSpec, origins: np.ndarray, values: np.ndarray, active: np.ndarray) -> Sampled:
    """Blocks of a field evaluated on chosen sub-blocks (origins (K, 3) int64, values
    (K, bs+1, bs+1, bs+1) float32, active (K, 2, 2, 2) bool) as the sample stage's output."""
    return Sampled(SparseField(spec.bs, origins, values, active=active), None, {})


def seam_pass(st: "Stitched", parts: list[dict], spec: BrickSpec, run=None) -> dict:
    """Simplify the raw bands the bricks left along their interior faces, now that both
    sides are in, as independent tasks: the faces of the stitched mesh st (scene units) that
    touch a band vertex or its one ring (the seam zone) are cut into cubes of one brick edge
    (SEAM_ROUNDS: first centred on the brick corners, so each cube holds the three seam
    planes through one corner and the cuts between cubes cross the bands; then a round on the
    cuts of the first, SEAM_CUT_RINGS rings around them, in cubes a quarter brick off, where
    they hold SEAM_CUT_SHARE of the faces), and
    each cube's faces are simplified as one open piece by :func:`seam_task` (no two cubes of
    a round share a face, and a vertex that faces of two cubes use stays where it is, so the
    pieces merge by replacing each cube's faces). spec: the job's (tolerance_mm, k_mm,
    brick, grid). run(fn, tasks) -> iterable of (index, result) runs the tasks (the job's
    engine; None: one after the other here); the merge is in cube order, so the mesh is the
    same whatever runs them.

    The error both ways stays within the tolerance over the whole mesh: each cube measures
    its new faces against the bricks' raw faces near it (the parts' ref_* of the kept
    pieces), and the raw points whose nearest face of the mesh before the round is one of its
    own faces against its new faces and the faces no cube of the round changes (a subset of
    the merged mesh, so a point's distance there only drops); a raw point nearest to a face
    no cube changes keeps its distance. Replaces st.vertices / st.faces. Returns info:
    simplified (any cube), faces_before / faces_after (of the seam zone), hausdorff (mm, the
    largest of the accepted cubes), cut_faces (the second round's faces, when it was skipped:
    SEAM_CUT_SHARE), rounds (per round: cubes, simplified, faces_before,
    faces_after, task_seconds (summed CPU), driver_seconds), seconds, lead_cpu_seconds (this
    process's CPU seconds, its thread's and the cube lookups' threads', from the pass's start
    to its first task made: what the workers wait for, the pass's serial share)."""
    t0, c0 = time.perf_counter(), time.thread_time()
    info = {"simplified": False, "faces_before": 0, "faces_after": 0, "hausdorff": [0.0, 0.0], "rounds": []}
    if st.band is None or not st.band.any() or spec.tolerance_mm is None:
        return info
    if run is None:
        def run(fn, tasks):
            return ((i, fn(*a)) for i, a in enumerate(tasks))
    V, F = st.vertices, st.faces
    free = st.band.copy()
    free[F[_touch(free, F)].ravel()] = True
    zone = _touch(free, F)
    rv, rf = [], []
    off = 0
    for p in parts:
        if "_kept_piece" not in p:
            continue
        if "ref_faces" in p:
            pv, pf, pp = p["ref_vertices"], p["ref_faces"], p["ref_piece"]
        else:                         # a brick too small to simplify: all of it is raw
            pv, pf, pp = p["vertices"], p["faces"], p["face_piece"]
        keepf = p["_kept_piece"][pp]
        if not keepf.any():
            continue
        rv.append(pv)
        rf.append(pf[keepf] + off)
        off += pv.shape[0]
    info["faces_before"] = int(zone.sum())
    if not rf:
        return info
    Rv = np.concatenate(rv)
    Rf = np.concatenate(rf).astype(np.int32)
    label = np.full(F.shape[0], -1, np.int64)
    net = 0
    for r, offset in enumerate(SEAM_ROUNDS):
        if r:
            zone = _cut_zone(F, label, V.shape[0])
            if zone.sum() < SEAM_CUT_SHARE * F.shape[0]:    # too few faces there to pay for a round
                info["cut_faces"] = int(zone.sum())
                break
        if not zone.any():
            break
        V, F, label, ri = _seam_round(V, F, zone, offset, spec, Rv, Rf, run)
        if not r:   # this thread's CPU before the pass's first task could start (the workers idle)
            info["lead_cpu_seconds"] = ri.pop("_lead_cpu", time.thread_time()) - c0
        ri.pop("_lead_cpu", None)
        info["rounds"].append(ri)
        net += ri["faces_after"] - ri["faces_before"]
        if ri["simplified"]:
            info["simplified"] = True
            info["hausdorff"] = [max(a, b) for a, b in zip(info["hausdorff"], ri["hausdorff"])]
    st.vertices, st.faces = V, np.ascontiguousarray(F, np.int32)
    st.band = None
    info["faces_after"] = info["faces_before"] + net
    info["seconds"] = time.perf_counter() - t0
    return info


def _cut_zone(F: np.ndarray, label: np.ndarray, nv: int) -> np.ndarray:
    """(F,) bool: the faces of the last round's cubes (label >= 0, the cube of each face; -1:
    none) within SEAM_CUT_RINGS rings of a vertex that faces of two cubes use (the cuts)."""
    lab = np.repeat(label, 3)
    inz = lab >= 0
    lo = np.full(nv, np.iinfo(np.int64).max)
    hi = np.full(nv, -1, np.int64)
    np.minimum.at(lo, F.ravel()[inz], lab[inz])
    np.maximum.at(hi, F.ravel()[inz], lab[inz])
    mark = (hi >= 0) & (lo < hi)
    zf = label >= 0
    for _ in range(SEAM_CUT_RINGS):
        mark[F[zf & _touch(mark, F)].ravel()] = True
    return zf & _touch(mark, F)


def _cells_near(x: np.ndarray, brick: float, offset: float, margin: float, keys: np.ndarray, nb: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """The cubes (edge brick, boundaries at (a + offset) * brick) within margin (per axis) of
    each point x (N, 3) float64 grid index units, among the sorted cube keys keys (K,) int64
    (:func:`_cube_key` of nb): (item (T,) int64, position in keys (T,) int64), sorted by
    position, and within a position by the offset (dx, dy, dz) of the cube from the point's
    lowest one (dx slowest), then by item. One pass of :func:`_cells_near_nb` (the driver's
    share of the seam pass: the numpy twin, :func:`_cells_near_np`, took 0.05-0.15 s per
    600 k points in passes over N x 3 temporaries). margin >= 0 (the twin's reach assumes it)."""
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    if not keys.size:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return _cells_near_nb(np.ascontiguousarray(x, np.float64), float(brick), float(offset), float(margin),
                          np.ascontiguousarray(keys, np.int64), int(nb))


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _cells_near_nb(x, brick, offset, margin, keys, nb):  # pragma: no cover - compiled
    """:func:`_cells_near` (its numpy twin: :func:`_cells_near_np`), in two passes over the
    points, each visiting only the cubes of its own span: the hits per (cube, offset) bucket,
    then each hit at its bucket's cursor (buckets by cube, then offset; items in order within
    each: the twin's order)."""
    n = x.shape[0]
    nk = keys.size
    m = nb + 3
    a = np.empty((n, 3), np.int64)
    span = np.empty((n, 3), np.int64)
    smax = 1
    for i in range(n):
        for d in range(3):
            lo = np.int64(np.floor((x[i, d] - margin) / brick - offset))
            hi = np.int64(np.floor((x[i, d] + margin) / brick - offset))
            a[i, d] = lo
            span[i, d] = hi - lo + 1
            smax = max(smax, span[i, d])
    nbk = nk * smax ** 3
    counts = np.zeros(nbk + 1, np.int64)
    for p in range(2):
        if p == 1:
            for j in range(nbk):
                counts[j + 1] += counts[j]
            cur = counts[:nbk].copy()
            item = np.empty(counts[nbk], np.int64)
            pos = np.empty(counts[nbk], np.int64)
        for i in range(n):
            for dx in range(span[i, 0]):
                for dy in range(span[i, 1]):
                    for dz in range(span[i, 2]):
                        k = ((a[i, 0] + dx + 1) * m + (a[i, 1] + dy + 1)) * m + (a[i, 2] + dz + 1)
                        j = np.searchsorted(keys, k)
                        if j >= nk or keys[j] != k:
                            continue
                        bk = j * smax ** 3 + (dx * smax + dy) * smax + dz
                        if p == 0:
                            counts[bk + 1] += 1
                        else:
                            item[cur[bk]] = i
                            pos[cur[bk]] = j
                            cur[bk] += 1
    return item, pos


def _cells_near_np(x: np.ndarray, brick: float, offset: float, margin: float, keys: np.ndarray, nb: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_cells_near` in numpy (the twin of :func:`_cells_near_nb`)."""
    a = np.floor((x - margin) / brick - offset).astype(np.int64)
    span = np.floor((x + margin) / brick - offset).astype(np.int64) - a + 1
    item, pos = [], []
    wide = np.flatnonzero((span[:, 0] > 1) | (span[:, 1] > 1) | (span[:, 2] > 1))
    smax = int(span.max(initial=1))
    sw = span[wide]
    for dx in range(smax):
        for dy in range(smax):
            for dz in range(smax):
                if dx or dy or dz:    # only the items near a boundary reach a second cube
                    ok = wide[(sw[:, 0] > dx) & (sw[:, 1] > dy) & (sw[:, 2] > dz)]
                else:
                    ok = np.arange(x.shape[0])
                if not ok.size:
                    continue
                k = _cube_key(a[ok] + np.array([dx, dy, dz]), nb)
                j = np.minimum(np.searchsorted(keys, k), keys.size - 1)
                hit = keys[j] == k
                item.append(ok[hit])
                pos.append(j[hit])
    item = np.concatenate(item) if item else np.zeros(0, np.int64)
    pos = np.concatenate(pos) if pos else np.zeros(0, np.int64)
    # a stable sort of small integers is a radix sort
    order = np.argsort(pos.astype(np.uint16) if keys.size < 65536 else pos, kind="stable")
    return item[order], pos[order]


class Tasks:
    """A job's tasks made one by one as an engine takes them (:meth:`qjulia.distributed.engine.Engine.run`
    submits the first as they come, so they run while the driver makes the rest): n (how many)
    and an iterable of n argument tuples; iterated once. costs: None or (n,) the estimated
    cost of each (a cluster bundles short ones, :func:`qjulia.distributed.meshjob.run_counted`)."""

    def __init__(self, n: int, items, costs=None):
        self.n, self._items, self.costs = int(n), items, costs

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        if self._items is None:   # a second walk would silently run nothing
            raise RuntimeError("Tasks are made once: iterate them once")
        items, self._items = self._items, None
        return iter(items)


def _touch(mark: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(F,) bool: the faces f (F, 3) with a vertex marked in mark (V,) bool."""
    return mark[f[:, 0]] | mark[f[:, 1]] | mark[f[:, 2]]


def _centroids(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(F, 3) centroids of the faces f (F, 3) of vertices v (V, 3)."""
    return (v[f[:, 0]] + v[f[:, 1]] + v[f[:, 2]]) / 3.0


def _factorize(f: np.ndarray, scratch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the distinct indices of f (F, 3), f renumbered into
    them (F, 3) int32) without a sort; scratch: an int64 array over every index, -1 everywhere
    (left so)."""
    x = f.ravel()
    scratch[x] = np.arange(x.size)          # one position of each index (whichever write lands)
    first = scratch[x] == np.arange(x.size)
    u = x[first]
    scratch[u] = np.arange(u.size)
    out = scratch[x].reshape(-1, 3).astype(np.int32)
    scratch[u] = -1
    return u, out


def _corner_box(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (N, 3) of the corners x (N, 3, 3) of N triangles (elementwise over the corners:
    numpy's strided min over axis 1 is several times slower)."""
    return (np.minimum(np.minimum(x[:, 0], x[:, 1]), x[:, 2]), np.maximum(np.maximum(x[:, 0], x[:, 1]), x[:, 2]))


def _cube_key(c: np.ndarray, nb: int) -> np.ndarray:
    """One int64 per cube index c (N, 3) (from -1 to nb + 1 on each axis)."""
    m = nb + 3
    c = np.asarray(c, np.int64) + 1
    return (c[:, 0] * m + c[:, 1]) * m + c[:, 2]


def _seam_round(V, F, zone, offset, spec, Rv, Rf, run):
    """One round of :func:`seam_pass`: the zone's faces (F,) bool in cubes of one brick edge
    with boundaries at (a + offset) * brick (grid index units), a :func:`seam_task` per cube.
    Returns (vertices, faces, label (F',) int64: the cube of each face of the zone, -1
    elsewhere, the round's record)."""
    t0 = time.perf_counter()
    tol, k = float(spec.tolerance_mm), float(spec.k_mm)
    lo, h, B = np.asarray(spec.lo, np.float64), float(spec.h), float(spec.brick)
    nb = spec.bricks_per_axis
    # a face longer than SEAM_MAX_EDGE_VOX (a few of the bricks' simplified ring faces) stays
    # as it is: the cubes' reach past their boundaries is the longest face's
    ez = V[F[zone]]
    e2 = (SEAM_MAX_EDGE_VOX * h) ** 2
    ok = np.ones(ez.shape[0], bool)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        d = ez[:, i] - ez[:, j]
        ok &= np.einsum("ij,ij->i", d, d) <= e2
    zone = zone.copy()
    zone[np.flatnonzero(zone)[~ok]] = False
    zf = np.flatnonzero(zone)
    if not zf.size:   # only long faces: nothing to cut into cubes
        return V, F, np.full(F.shape[0], -1, np.int64), {
            "cubes": 0, "simplified": 0, "faces_before": 0, "faces_after": 0, "hausdorff": [0.0, 0.0],
            "task_seconds": 0.0, "driver_seconds": time.perf_counter() - t0, "_lead_cpu": time.thread_time()}
    ez = (ez[ok] - lo) / h                                # grid index units
    zlo, zhi = _corner_box(ez)
    cz = (ez[:, 0] + ez[:, 1] + ez[:, 2]) / 3.0
    cell = np.floor(cz / B - offset).astype(np.int64)
    del ez
    ck = _cube_key(cell, nb)
    if ck.min() >= 0 and ck.max() < 4 * ck.size + 4096:   # np.unique of small keys, by a count
        present = np.bincount(ck) > 0          # (the same keys and inverse; memory of the key range,
        keys = np.flatnonzero(present)         # so only where it is within a few times the faces')
        c = np.cumsum(present)
        c -= 1
        rinv = c[ck]
        del present, c
    else:
        keys, rinv = np.unique(ck, return_inverse=True)
    del ck
    lab = np.full(F.shape[0], -1, np.int64)
    lab[zf] = rinv
    # how far the cubes' faces reach past their cubes, and how far a raw point measured by a
    # cube can lie from its faces (a raw point is within the tolerance of the mesh)
    c_lo = (cell + offset) * B
    over = float(max(0.0, (c_lo - zlo).max(initial=0.0), (zhi - (c_lo + B)).max(initial=0.0)))
    del c_lo, cell
    reach = tol + 0.5 * h * k                              # mm
    g = reach / (k * h)                                    # voxels
    # the faces no cube changes that the cubes' raw points can be nearest to: the rest of the
    # mesh within SEAM_REF_RINGS + 1 rings of the zone
    near = np.zeros(V.shape[0], bool)
    near[F[zf].ravel()] = True
    rest = ~zone
    for _ in range(SEAM_REF_RINGS + 1):
        near[F[rest & _touch(near, F)].ravel()] = True
    frozen = np.flatnonzero(rest & _touch(near, F))
    scratch = np.full(V.shape[0], -1, np.int64)
    rscratch = np.full(Rv.shape[0], -1, np.int64)
    # the vertices only one cube's faces use (the others stay: a cube's open rim, and a
    # vertex a face outside the cube also uses)
    vlo = np.full(V.shape[0], np.iinfo(np.int64).max)
    vhi = np.full(V.shape[0], -2, np.int64)
    lab3 = np.repeat(lab, 3)
    np.minimum.at(vlo, F.ravel(), lab3)
    np.maximum.at(vhi, F.ravel(), lab3)
    own_v = np.where(vlo == vhi, vhi, -1)
    del vlo, vhi, lab3
    # each cube's faces and raw points: by one position of each (a face's first corner for
    # the raw faces, whose edges are under two voxels; the centroid for the others), within
    # reach of the cube's own faces (the points: all of them; the faces: those that can be
    # nearer to such a point, or to a new face's sample, than the tolerance)
    # (the three lookups side by side on this process's threads: the kernel runs without the
    # GIL, and nothing else runs before the pass's first task)
    def timed_near(*a):   # (its result, its thread's CPU seconds): the lead counts the pool's CPU too
        t = time.thread_time()
        return _cells_near(*a), time.thread_time() - t
    with ThreadPoolExecutor(3) as pool:
        near3 = [pool.submit(timed_near, x, B, offset, over + 2 * g + m, keys, nb)
                 for x, m in ((cz, 0.5 * SEAM_MAX_EDGE_VOX),
                              ((_centroids(V, F[frozen]) - lo) / h, 0.5 * SEAM_MAX_EDGE_VOX),
                              ((Rv[Rf[:, 0]] - lo) / h, 2.0))]
        done3 = [x.result() for x in near3]
    (zi, zp), (fi, fp), (ri_, rp) = [x[0] for x in done3]
    pool_cpu = sum(x[1] for x in done3)
    cuts = [np.searchsorted(x, np.arange(keys.size + 1)) for x in (zp, fp, rp)]
    # the largest cubes first (the engine starts tasks in the order given: a short tail);
    # each cube's task is made as the engine takes it, so the workers start on the first
    # while this process makes the rest
    nown = np.bincount(rinv, minlength=keys.size)
    order = np.argsort(-nown, kind="stable")
    meta = [None] * keys.size
    prep = [time.perf_counter() - t0]

    def task(j):
        c = time.perf_counter()
        ri.setdefault("_lead_cpu", time.thread_time() + pool_cpu)
        zj = zf[zi[cuts[0][j]:cuts[0][j + 1]]]
        mine = lab[zj] == j
        own, oth = zj[mine], zj[~mine]
        fro = frozen[fi[cuts[1][j]:cuts[1][j + 1]]]
        a, b = own.size, own.size + oth.size
        lv, linv = _factorize(np.concatenate([F[own], F[oth], F[fro]]), scratch)
        ru, rinv_ = _factorize(Rf[ri_[cuts[2][j]:cuts[2][j + 1]]], rscratch)
        rvj = Rv[ru] * k                                   # the raw faces near the cube, and its raw points
        meta[j] = (lv, own)
        prep[0] += time.perf_counter() - c
        return V[lv] * k, linv[:a], linv[a:b], linv[b:], own_v[lv] != j, rvj, rinv_, tol, reach

    ri = {"cubes": int(keys.size), "simplified": 0, "faces_before": int(zf.size), "faces_after": int(zf.size),
          "hausdorff": [0.0, 0.0], "task_seconds": 0.0}
    drop = np.zeros(F.shape[0], bool)
    newf = [None] * keys.size
    cpu = np.zeros(keys.size)
    Vn = V.copy()
    merge = 0.0
    # each result merged as it arrives (the cubes' moved vertices and own faces are disjoint;
    # the new faces are joined in cube order, so the mesh is the same in any order of arrival)
    got = 0
    costs = (SEAM_S_PER_TASK + SEAM_S_PER_FACE * nown[order] + SEAM_S_PER_REF * np.diff(cuts[2])[order]).tolist()
    for i, r in run(seam_task, Tasks(keys.size, (task(int(j)) for j in order), costs)):
        c = time.perf_counter()
        got += 1
        j = int(order[i])
        cpu[j] = float(r["cpu_seconds"])
        if r["simplified"]:
            lv, own = meta[j]
            gv = lv[r["source"]]                          # the mesh's vertex of each output vertex
            mv = r["move"]
            Vn[gv[mv]] = r["vertices"][mv] / k
            drop[own] = True
            newf[j] = gv[r["faces"]]
            ri["simplified"] += 1
            ri["faces_after"] += int(r["faces"].shape[0]) - int(own.size)
            ri["hausdorff"] = [max(x, float(y)) for x, y in zip(ri["hausdorff"], r["hausdorff"])]
        merge += time.perf_counter() - c
    if got != keys.size:   # every cube's result is merged, or the seam would keep holes of raw faces
        raise RuntimeError(f"seam pass: {got} results for {keys.size} cube tasks")
    t1 = time.perf_counter()
    ri["task_seconds"] = float(sum(cpu.tolist()))
    done = [j for j in range(keys.size) if newf[j] is not None]
    if done:
        F = np.concatenate([F[~drop]] + [newf[j] for j in done])
        lab = np.concatenate([lab[~drop]] + [np.full(newf[j].shape[0], j, np.int64) for j in done])
        V, F = repair.compact(Vn, F)
        F = np.ascontiguousarray(F, np.int32)
    ri["driver_seconds"] = prep[0] + merge + time.perf_counter() - t1
    return V, F, lab, ri


def seam_task(v: np.ndarray, own: np.ndarray, other: np.ndarray, frozen: np.ndarray, lock: np.ndarray,
              ref_v: np.ndarray, ref_f: np.ndarray, tol: float, reach: float) -> dict:
    """Simplify one cube of the seam pass (:func:`seam_pass`), in millimetres: v (V, 3)
    float64 the vertices of the faces own (the cube's, (F1, 3) int32 into v), other (those
    of the round's other cubes near it) and frozen (those no cube of the round changes, near
    it); lock (V,) bool the vertices that stay (used by faces outside the cube); ref_v (R, 3)
    / ref_f (G, 3) int32 the raw surface near the cube, whose vertices are the raw points near
    it, of which those nearer to the own faces than to any other or frozen face are measured
    against the new faces and the frozen ones (the other cubes' are changing meanwhile); only
    the points within reach (mm) of the own faces count (a raw point lies within the
    tolerance of the mesh before the round). :func:`simplify_piece` within tol (mm) both
    ways, the open rim kept. Returns simplified (bool), vertices (V', 3) float64 mm, faces (F', 3) int32 into them, source (V',) int64
    the index into v of each output vertex, move (V',) bool the output vertices that moved (off
    the rim, not locked), hausdorff (2,) mm, points (the raw points measured), cpu_seconds."""
    from ..meshing.distance import TriangleGrid, exact_within
    c0 = time.process_time()
    v = np.asarray(v, np.float64).reshape(-1, 3)
    nv = v.shape[0]
    pts = ref_v

    def within(f, p, ub):    # min(distance, ub): the bound keeps a far point's search short
        return exact_within(p, ub, v, f) if f.shape[0] and p.shape[0] else np.asarray(ub, np.float64)
    mine = np.zeros((0, 3))
    if own.shape[0] and pts.shape[0]:
        d = within(own, pts, np.full(pts.shape[0], reach))
        near = d < reach
        p, d = pts[near], d[near]
        ub = d + 1e-9 * max(reach, 1e-300)
        mine = p[(within(frozen, p, ub) > d) & (within(other, p, ub) >= d)]
    sv, loc = np.unique(own, return_inverse=True)
    f_loc = loc.reshape(-1, 3).astype(np.int32)

    def back(vs, fs, src):
        if not mine.shape[0]:
            return np.zeros(0)
        return TriangleGrid(np.concatenate([v, vs]), np.concatenate([frozen, fs + nv]).astype(np.int32)).distances(mine)
    out = {"simplified": np.bool_(False), "vertices": np.zeros((0, 3)), "faces": np.zeros((0, 3), np.int32),
           "source": np.zeros(0, np.int64), "move": np.zeros(0, bool), "hausdorff": np.zeros(2),
           "points": np.int64(mine.shape[0])}
    if ref_f.shape[0] and f_loc.shape[0]:
        vs, fs, src, si = simplify_piece(v[sv], f_loc, tol, locked=lock[sv], ref=(ref_v, ref_f), points=mine,
                                         back=back, min_faces=SEAM_MIN_FACES)
        if si["simplified"]:
            from ..meshing.simplify import boundary_vertices
            move = ~(boundary_vertices(f_loc, sv.size) | lock[sv])[src]
            out.update(simplified=np.bool_(True), vertices=vs, faces=np.ascontiguousarray(fs, np.int32),
                       source=sv[src].astype(np.int64), move=move,
                       hausdorff=np.asarray(si["hausdorff"], np.float64))
    out["cpu_seconds"] = np.float64(time.process_time() - c0)
    return out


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
    band: np.ndarray | None = None   # (V,) bool: vertices of the bricks' raw seam bands (None: none)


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
    for i, p in enumerate(parts):      # which of each part's pieces were kept (the seam pass's reference)
        p["_kept_piece"] = is_good[comp[npc[i]:npc[i + 1]]]
    faces = np.concatenate([remap[p["faces"].astype(np.int64) + nv[i]][is_good[comp[p["face_piece"] + npc[i]]]]
                            for i, p in enumerate(parts)])
    used = np.zeros(verts.shape[0], bool)
    used[faces.ravel()] = True
    cm = (np.cumsum(used) - 1).astype(np.int32)
    band = None
    if any("band" in p and p["band"].size for p in parts):
        b = np.zeros(verts.shape[0], bool)
        b[remap[np.concatenate([p["band"].astype(np.int64) + nv[i] for i, p in enumerate(parts) if "band" in p])]] = True
        band = b[used]
    verts, faces = verts[used], cm[faces]
    volume = float(vol_c[good].sum() / 6.0)
    if volume < 0:   # marching cubes winds outward; a negative volume means it did not
        faces = np.ascontiguousarray(faces[:, ::-1])
    return Stitched(verts, np.ascontiguousarray(faces, np.int32), degenerate,
                    int(good.size), int(counts.size - good.size), sorted((int(c) for c in counts[good]), reverse=True),
                    float(area_c[good].sum() / 2.0), abs(volume), int((vol_c > 0).sum()), int((vol_c < 0).sum()),
                    int(counts[good].sum()), int(same.sum()), n_void_drop, band)


def lines_per_axis(n: int, spacing: int) -> int:
    """Seed lines along each axis of a grid of n cells at spacing samples."""
    return max(0, math.ceil(n / spacing) - 1) ** 2
