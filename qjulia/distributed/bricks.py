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
   and simplification to the tolerance (:func:`simplify_piece`, the project's QEM) with the
   brick's boundary and a band along its interior faces locked (the seam pass simplifies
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
4. **the seam pass** (:func:`seam_pass`, in the driver once every brick is in): the raw
   bands along the seams and their ring, one open piece, simplified by the same QEM and
   measured against the bricks' raw faces there, so the stitched mesh has about the faces
   of one process at the same tolerance (classic at 1024 in bricks of 256: 1.002 x).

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
from dataclasses import dataclass

import numpy as np

from ..meshing import repair
from ..meshing.extract import edge_keys, march_blocks, weld_blocks
from ..meshing.sampling import Grid, flood_subblocks, seed_subblocks, subblocks_per_axis

__all__ = ["BrickSpec", "seed_task", "brick_task", "thin_task", "thick_task", "new_seeds", "stitch", "Stitched",
           "bricks_of", "lines_per_axis", "LINES_PER_TASK", "simplify_piece", "seam_pass"]

#: seed lines per seed task (about 10 us each at 512, a few tens at 4096)
LINES_PER_TASK = 40000
#: a brick piece under this many faces is not simplified (too little to gain)
MIN_SIMPLIFY_FACES = 200
#: simplify_piece cuts a piece into slabs of about this many faces (at most MAX_SLABS),
#: collapsed in parallel on numba's threads (a function of the size alone: the same output
#: with any number of threads)
PIECE_SLAB_FACES = 60_000
MAX_SLABS = 16
#: a brick leaves the vertices within this many voxels of its interior faces raw (locked):
#: the seam pass simplifies that band once both sides are in (:func:`seam_pass`)
SEAM_BAND_VOX = 2.0
#: a brick returns the raw faces the seam pass may replace (those collapsed into its faces
#: that touch the band or the band's ring) and this many rings of raw faces around them:
#: the surface the seam pass measures its error against
SEAM_REF_RINGS = 2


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
    """Flood, mesh, clean and simplify one brick from its seeds (module docs, step 2).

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
    sf, out = flood_subblocks(grid, spec.params, spec.level, np.asarray(seeds, np.int64), bs=spec.bs,
                              box=(lo, hi), backend=spec.backend)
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
    origins, values, active = sf.origins, sf.values, sf.active
    del sf
    return _mesh_brick(spec, lo, hi, origins, values, active, res, t0, c0)


def _mesh_brick(spec: BrickSpec, lo: np.ndarray, hi: np.ndarray, origins: np.ndarray, values: np.ndarray,
                active: np.ndarray, res: dict, t0: float, c0: float) -> dict:
    """The brick task after its field is sampled (blocks at origins (K, 3) with values
    (K, bs+1, bs+1, bs+1) float32 and active sub-blocks (K, 2, 2, 2), of the brick with
    sub-block box lo, hi): marching cubes, welding, cleaning, simplification; res gets the
    result keys (:func:`brick_task`). t0, c0: the task's start (wall and CPU clocks)."""
    grid = spec.grid
    vb, fb, bd = march_blocks(origins, values, active=active)
    del origins, values, active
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
        k = spec.k_mm
        piece_raw = piece
        vs_mm, fs, src, info = simplify_piece(v * k, f, spec.tolerance_mm, locked=band | on_rim)
        if info["simplified"]:
            # every vertex's piece (a vertex need not be the first corner of any face: labelling
            # by first corners only left the others in piece 0, so a small piece's faces could
            # stay with the big one or the big one's go with a dropped piece: open edges)
            vpiece = np.full(v.shape[0], -1, np.int32)
            vpiece[f] = piece[:, None]
            piece = vpiece[src[fs[:, 0]]]
            vs = vs_mm / k
            on_rim, key_all, band = on_rim[src], key_all[src], band[src]
            keep = on_rim | band
            vs[keep] = v[src[keep]]          # locked: the raw positions, bit for bit
            vmap = info["vertex_map"]
        else:
            vs, fs, vmap = v, f, np.arange(v.shape[0])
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
    v, f, k = raw["vertices"], raw["faces"], spec.k_mm
    on_rim = np.zeros(v.shape[0], bool)
    on_rim[raw["locked"]] = True
    out = []
    for t in tolerances:
        r = {"vertices": v, "faces": f, "locked": raw["locked"], "piece_area2": raw["piece_area2"]}
        if f.shape[0] >= MIN_SIMPLIFY_FACES:
            vs_mm, fs, src, info = simplify_piece(v * k, f, t, locked=on_rim)
            if info["simplified"]:
                vs = vs_mm / k
                keep = on_rim[src]
                vs[keep] = v[src[keep]]          # locked: the raw positions, bit for bit
                r.update(vertices=vs, faces=np.ascontiguousarray(fs, np.int32),
                         locked=np.flatnonzero(keep).astype(np.int32))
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
    it (the first step of thickening in bricks, :func:`qjulia.meshing.pipeline._thicken`'s
    wall thickness there): keys (K,) int64 the active sub-blocks of the brick's box and its
    halo (every brick's survey, :attr:`BrickSpec.survey`), which must reach past the brick
    by the longest chord that counts (upto, scene units) plus the reach of the balls
    around the core points that can touch the brick's samples. The field is evaluated there
    (:func:`qjulia.meshing.pipeline.field_on_subs`, a function of the global sample index),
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
    from ..meshing.pipeline import field_on_subs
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
        vb, fb, bd = march_blocks(origins, values, active=active)
        del origins, values, active
        vi, f = weld_blocks(vb, fb, bd, grid.n)
        del vb, fb, bd
        f = np.asarray(f, np.int32)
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
    (:func:`qjulia.meshing.pipeline.thickened_blocks`, inside the brick's box), then the
    brick task's meshing, cleaning and simplification (:func:`brick_task`; its result keys,
    outgoing and visited empty)."""
    from ..meshing.pipeline import thickened_blocks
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
    return _mesh_brick(spec, lo, hi, origins, values, active, res, t0, c0)


def simplify_piece(v: np.ndarray, f: np.ndarray, tolerance: float, *, locked: np.ndarray | None = None,
                   ref: tuple | None = None, points: np.ndarray | None = None, back=None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Simplify a mesh piece, open or closed, within tolerance both ways with the project's
    QEM (:func:`qjulia.meshing.simplify.simplify_qem`, the settings of
    :func:`qjulia.meshing.repair.simplify_to_error`'s "qem" engine): THE simplification of a
    brick and of a seam (never pymeshlab: that stays opt-in, in one process).

    v (V, 3) float64 and tolerance in the same units (mm here); f (F, 3) int32 outward;
    locked (V,) bool: vertices kept where they are with all their edges (the vertices on
    open edges are locked anyway). The error is measured exactly
    (:class:`qjulia.meshing.distance.TriangleGrid`): every output vertex, centroid and edge
    midpoint to the reference surface ref = (vertices, faces) (default: the input), and
    every point of points (P, 3) (default: the input vertices) to the output, by back(vs, fs,
    src) -> (P,) distances when given (the seam pass measures against the whole mesh
    around the piece). Over the bound, a second pass locks the input vertices around
    the outliers (repair.PROTECT_AT of the bound, repair.PROTECT_RINGS rings) and lowers
    the cost cap (as repair.simplify_to_error); failing that the input is kept.

    A pass is accepted when it has fewer faces, both maxima are within the bound, and it
    keeps every open edge exactly (the same vertices in the same direction: the seam the
    neighbour stitches to) and adds no non-manifold, misoriented or degenerate edge
    (:func:`repair.check_mesh`). Returns (vertices (V', 3) float64, faces (F', 3) int32,
    source (V',) int64: the input vertex each output vertex is, info: simplified (False:
    the input itself), passes, faces (per pass), hausdorff [output <- points, output ->
    ref] of the accepted pass (0 when not simplified), locked (count))."""
    from scipy.spatial import cKDTree

    from ..meshing.distance import TriangleGrid, sample_sources, surface_samples
    from ..meshing.simplify import SimplifySettings, simplify_qem
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int32)
    nv, nf = v.shape[0], int(f.shape[0])
    ident = np.arange(nv, dtype=np.int64)
    lock = np.zeros(nv, bool) if locked is None else np.array(locked, bool)
    info = {"simplified": False, "passes": 0, "faces": [], "hausdorff": [0.0, 0.0], "locked": int(lock.sum())}
    if nf < MIN_SIMPLIFY_FACES or lock[f].all():
        return v, f, ident, info
    pts_in = v if points is None else np.asarray(points, np.float64)
    grid_ref = TriangleGrid(*(ref if ref is not None else (v, f)))
    before = repair.check_mesh(v, f, components=0)
    open_in = _open_edges(f, nv)
    k_cost = repair.QEM_COST_AT
    tree = None
    # slabs collapsed in parallel (numba threads) from a piece of PIECE_SLAB_FACES faces up: a
    # brick is smaller than a whole mesh, whose slabs simplify_qem sizes for one process
    slabs = int(max(1, min(MAX_SLABS, nf // PIECE_SLAB_FACES)))
    for p in range(2):
        vs, fs, qi = simplify_qem(v, f, SimplifySettings(max_cost=(k_cost * tolerance) ** 2,
                                                         max_dist=repair.QEM_NEAR_AT * tolerance), locked=lock,
                                  bricks=slabs)
        src = qi["source"]
        if fs.shape[0] == 0:
            break
        d_in = back(vs, fs, src) if back is not None else TriangleGrid(vs, fs).distances(pts_in)
        samples = surface_samples(vs, fs)
        d_out = grid_ref.distances(samples)
        err = [float(d_in.max(initial=0.0)), float(d_out.max(initial=0.0))]
        info["passes"] += 1
        info["faces"].append(int(fs.shape[0]))
        info.setdefault("errors", []).append(err)
        if max(err) <= tolerance and fs.shape[0] < nf:
            chk = repair.check_mesh(vs, fs, components=0)
            if (chk.boundary_edges == before.boundary_edges and chk.nonmanifold_edges == 0
                    and chk.misoriented_edges == 0 and chk.degenerate_faces == 0
                    and np.array_equal(_open_edges(src[fs], nv), open_in)):
                info.update(simplified=True, hausdorff=err, vertex_map=qi["vertex_map"])
                return vs, fs, src, info
            info["rejected"] = str(chk)
            break
        if p == 1:
            break
        # pass 2: the input vertices around the outliers locked, the cost cap lowered
        limit = repair.PROTECT_AT * tolerance
        bad = np.zeros(nv, bool)
        far = d_in > limit
        if far.any():
            if points is None:
                bad[far] = True
            else:
                if tree is None:
                    tree = cKDTree(v)
                bad[np.asarray(tree.query(pts_in[far], k=min(4, nv))[1]).ravel()] = True
        hit = np.zeros(vs.shape[0], bool)
        hit[sample_sources(vs.shape[0], fs, np.flatnonzero(d_out > limit)).ravel()] = True
        vmap = qi["vertex_map"]
        hit[vmap[bad]] = True           # and whatever was collapsed into the same survivor
        bad |= hit[vmap]
        for _ in range(repair.PROTECT_RINGS):
            bad[f[bad[f].any(axis=1)].ravel()] = True
        lock = lock | bad
        k_cost *= max(0.5, min(1.0, repair.PASS2_COST * tolerance / max(max(err), 1e-300)))
        info["locked"] = int(lock.sum())
    return v, f, ident, info


def seam_pass(st: "Stitched", parts: list[dict], tolerance: float, k_mm: float) -> dict:
    """Simplify the raw bands the bricks left along their interior faces, now that both
    sides are in: the faces of the stitched mesh st (scene units) that touch a band vertex or
    its one ring, simplified as one open piece (its rim stays) by :func:`simplify_piece` in
    millimetres (k_mm mm per scene unit) within tolerance (mm) of the raw surface (the
    parts' raw faces near their faces, ref_*, of the kept pieces) and the raw points to the
    new piece with the faces around it. Replaces st.vertices / st.faces when accepted. Returns info:
    simplified, faces_before / faces_after (of the piece), hausdorff (mm), seconds."""
    from ..meshing.distance import TriangleGrid
    t0 = time.perf_counter()
    info = {"simplified": False, "faces_before": 0, "faces_after": 0, "hausdorff": [0.0, 0.0]}
    if st.band is None or not st.band.any():
        return info
    V, F = st.vertices, st.faces
    free = st.band.copy()
    free[F[free[F].any(axis=1)].ravel()] = True
    S = free[F].any(axis=1)
    sv, loc = np.unique(F[S], return_inverse=True)
    f_loc = loc.reshape(-1, 3).astype(np.int32)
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
    info["faces_before"] = int(f_loc.shape[0])
    if not rf:
        return info
    Rv = np.concatenate(rv) * k_mm
    Rf = np.concatenate(rf)
    used = np.zeros(Rv.shape[0], bool)
    used[Rf.ravel()] = True
    pts = Rv[used]
    rest = F[~S]
    # the raw points measured against the new piece and the faces around it
    # (SEAM_REF_RINGS + 1 rings: the raw surface there is within that of the piece)
    near = np.zeros(V.shape[0], bool)
    near[sv] = True
    for _ in range(SEAM_REF_RINGS + 1):
        near[rest[near[rest].any(axis=1)].ravel()] = True
    rest_near = rest[near[rest].any(axis=1)]
    Vmm = V * k_mm

    def back(vs, fs, src):
        allv = np.concatenate([Vmm, vs])
        allf = np.concatenate([rest_near, fs + V.shape[0]]).astype(np.int32)
        return TriangleGrid(allv, allf).distances(pts)

    vs, fs, src, si = simplify_piece(Vmm[sv], f_loc, tolerance, ref=(Rv, Rf), points=pts, back=back)
    info.update(passes=si["passes"], faces_passes=si["faces"], errors=si.get("errors"), rejected=si.get("rejected"))
    if si["simplified"]:
        from ..meshing.simplify import boundary_vertices
        g = sv[src]                                   # the stitched vertex of each output vertex
        move = ~boundary_vertices(f_loc, sv.size)[src]
        V = V.copy()
        V[g[move]] = vs[move] / k_mm
        nf = np.concatenate([rest, g[fs]])
        usedv = np.zeros(V.shape[0], bool)
        usedv[nf.ravel()] = True
        cm = (np.cumsum(usedv) - 1).astype(np.int64)
        st.vertices, st.faces = V[usedv], np.ascontiguousarray(cm[nf], np.int32)
        st.band = None
        info.update(simplified=True, faces_after=int(fs.shape[0]), hausdorff=si["hausdorff"])
    info["seconds"] = time.perf_counter() - t0
    return info


def _open_edges(faces: np.ndarray, nv: int) -> np.ndarray:
    """Sorted int64 keys a * nv + b of the directed edges (a, b) of faces (F, 3) used once
    (in either direction): a brick piece's open boundary, which its neighbour's must match
    exactly. (One sort of the undirected keys: numpy's isin over 3F keys cost seconds.)"""
    f = np.asarray(faces, np.int64)
    a = f.ravel()
    b = f[:, [1, 2, 0]].ravel()
    und = np.minimum(a, b) * nv + np.maximum(a, b)
    order = np.argsort(und, kind="stable")
    u = und[order]
    once = np.ones(u.size, bool)
    if u.size > 1:
        dup = u[1:] == u[:-1]
        once[1:] &= ~dup
        once[:-1] &= ~dup
    k = order[once]
    return np.sort(a[k] * nv + b[k])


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
