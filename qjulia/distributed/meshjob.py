"""The bricked surface stages of a mesh job: :func:`bricked_solid` runs sample .. simplify
of :func:`qjulia.meshing.pipeline.mesh` brick by brick and hands the stitched Solid to the
pipeline's later stages (flat base, scale, gate, report, write: the same functions as in
one process; :func:`mesh_bricked` is ``mesh(..., bricks=Bricks(...))``).

Phases (Reporter): (detail), seed (tasks: parts of the seed lines), (target: the probe
bricks of a face target, :func:`target_tolerance`), brick (tasks: bricks and
their follow-up rounds, see :mod:`qjulia.distributed.bricks`), with print.min_thickness_mm
thin and thicken (the rounds only flood; :func:`thicken_bricks`), stitch, seam (tasks: the cubes of
the seam pass, :func:`qjulia.distributed.bricks.seam_pass`), then the pipeline's.
With several bricks the driver holds the seeds, the brick results as they arrive
(simplified, when a tolerance applies) and the stitched mesh, never the raw full-resolution
mesh (unless no simplification was asked for). A plan of one brick (:func:`one_brick_solid`)
is the in-process job in the driver: it holds (and caches) the raw mesh as that job does. Without simplification the mesh is the single-process mesh: the
same grid-edge vertices and faces (positions equal up to scikit-image's float32 rounding of
its atlas coordinates, < 3e-4 voxel).
"""
from __future__ import annotations

import json
import logging
import math
import resource
import time
from dataclasses import dataclass
from functools import partial, update_wrapper
from itertools import islice

import numpy as np

from ..io.files import json_bytes
from ..io.progress import Reporter
from ..meshing import repair
from ..meshing.pipeline import mesh
from ..meshing.sampling import line_spacing
from ..meshing.stages.brick import one_brick
from ..meshing.stages.clean import no_surface
from ..meshing.stages.export import MeshResult
from ..meshing.stages.job import MeshJob
from ..meshing.stages.types import Solid
from ..scene import Scene
from .bricks import (LINES_PER_TASK, BrickSpec, brick_task, bricks_of, lines_per_axis, new_seeds, seam_pass,
                     probe_task, seed_task, stitch, thick_task, thin_task, Tasks, _keys_to_subs)
from .cache import TaskCache, digest, pack_arrays
from .engine import Engine, InProcess, counting_compiles, each, guided_groups

__all__ = ["mesh_bricked", "bricked_solid", "Bricks", "refuse_unbrickable", "choose_brick", "brick_below",
           "brick_memory_gb",
           "BrickError", "run_counted"]

log = logging.getLogger(__name__)

#: brick edges tried by choose_brick, largest first
BRICK_SIZES = (512, 384, 256, 192, 128, 96, 64, 32, 16, 8)


#: measured cost of a brick task (sample, extract, weld, QEM, its error measurement) per seed
#: sub-block of its first round (the seeds grow with the surface in the brick): CPU seconds
#: SECONDS_PER_BRICK + SECONDS_PER_SEED per seed (classic, bricks of 256 at 2048, each in its
#: own process under load: 0.8 CPU s at 493 seeds, 1.8 at 5.3 k, 4.8 at 17.8 k; the wall
#: seconds were 2.9, 6.0, 16.9: a loaded machine gives a task a fraction of a core; checked on
#: 4096 bricks of 256: 0.81-0.90x, and the 1024 job's bricks of 512 at 37.8 k seeds: 9.3-9.9 s
#: against 9.4; a worker's first large brick also compiles numba kernels, not counted), and the
#: worker's peak memory at a brick of that many seeds,
#: interpolated in WORKER_MB_AT_SEEDS (beyond its last point, along its last segment): the
#: estimate said before a bricked job's bricks start (:func:`estimate`). Measured on classic:
#: bricks of 256 at 2048 each in its own process (tools/bench_distributed.py --predict): 227 MB
#: at 493 seeds, 430 MB at 17.8 k; the 2048 job in bricks of 512 on 2 workers: both workers
#: 1.65 GB, the fullest bricks 89.3 k seeds
SECONDS_PER_SEED = 2.3e-4
SECONDS_PER_BRICK = 0.7
WORKER_MB_AT_SEEDS = ((0, 220.0), (493, 227.0), (17_800, 430.0), (89_309, 1650.0))
#: first-round seeds in the fullest brick of edge b cells: SEEDS_AT_256 * (b / 256) ** SEEDS_EXPONENT
#: (classic at 2048: 17.8 k in bricks of 256, 89.3 k in bricks of 512; the surface is
#: fractal, so it grows faster than the brick's cross-section): what :func:`choose_brick`
#: sizes bricks by
SEEDS_AT_256 = 17_800.0
SEEDS_EXPONENT = 2.33
#: the driver's seeds, stitch, seam pass, gate, report and write per second of brick work
#: (the 2048 job in bricks of 512 on 2 workers: 75 s against 1404 s of brick work, under the
#: same load)
DRIVER_SHARE = 0.06


#: bundling a cluster's short tasks (:func:`run_counted`): the CPU seconds of a brick task,
#: BUNDLE_S_PER_BRICK + BUNDLE_S_PER_SEED per first-round seed (fitted on classic at 384 in
#: bricks of 64, 68 bricks of 7 to 951 seeds, 0.009 to 0.35 s, warm), and the most CPU
#: seconds of tasks one bundle holds (past it the driver's 3.5-4 ms a task is under 0.4 %)
BUNDLE_S_PER_BRICK = 9e-4
BUNDLE_S_PER_SEED = 3.6e-4
BUNDLE_MAX_S = 1.0


def brick_memory_gb(brick: int) -> float:
    """Estimated peak memory (GB) of a worker running a brick task of `brick` cells per side:
    :func:`worker_gb` of the fullest brick's seeds (SEEDS_AT_256, SEEDS_EXPONENT)."""
    return worker_gb(SEEDS_AT_256 * (brick / 256.0) ** SEEDS_EXPONENT)


def worker_gb(seeds: float) -> float:
    """Estimated peak memory (GB) of a worker whose largest brick task has `seeds` first-round
    seed sub-blocks (WORKER_MB_AT_SEEDS)."""
    xs, ys = np.array(WORKER_MB_AT_SEEDS, np.float64).T
    x = float(seeds)
    if x <= xs[-1]:
        return float(np.interp(x, xs, ys)) / 1e3
    return float(ys[-1] + (x - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2])) / 1e3


def estimate(seeds_per_brick: list[int], workers: int) -> dict:
    """Predicted cost of a bricked job from its first round's seed sub-blocks per brick:
    {bricks, seconds (wall on `workers` free cores: the brick work, SECONDS_PER_BRICK and
    SECONDS_PER_SEED per seed of CPU time, spread over the workers, at least the largest
    brick, plus the driver's DRIVER_SHARE of the work; a loaded machine takes longer), worker_gb (the
    largest brick's task: :func:`worker_gb`), brick_seconds (the largest brick's)}."""
    s = np.asarray(seeds_per_brick, np.float64)
    per = SECONDS_PER_BRICK + SECONDS_PER_SEED * s
    work = float(per.sum())
    wall = max(work / max(1, workers), float(per.max(initial=0.0))) + DRIVER_SHARE * work
    return {"bricks": int(s.size), "seconds": wall, "brick_seconds": float(per.max(initial=0.0)),
            "worker_gb": worker_gb(s.max(initial=0.0))}


#: a face target in bricks: the tolerance that gives it, found on this many sample bricks
#: (the bricks at the middles of equal shares of the seeds, bricks ordered by seeds), each simplified at
#: the two tolerances FACE_TARGET_PROBE voxels with only its boundary planes locked (no seam
#: band: the seam pass simplifies the band later) and its faces counted at the density off the
#: locked vertices (:func:`_probe_faces`): a power law faces = a * tolerance^b
#: through the two totals, scaled from the sample's seeds to the job's and by FACE_TARGET_JOB_GAIN
FACE_TARGET_SAMPLE = 3
FACE_TARGET_PROBE = (0.25, 1.0)
#: the faces of the stitched job (bricks with their seam bands, then the seam pass) per face of
#: its bricks simplified alone at the same tolerance (the probes' count): measured 0.82-0.85 on
#: classic at 128 and 192 in bricks of 32 and 64 (all bricks probed: 20.1 k faces predicted, 17.1 k
#: in the job)
FACE_TARGET_JOB_GAIN = 0.83


def _probe_faces(r: dict) -> float:
    """A probe brick's faces as if its locked boundary strip were simplified like the rest:
    the faces off the locked vertices per unit of their area, times the brick's raw area."""
    v, f = r["vertices"], r["faces"]
    off = ~np.isin(f, r["locked"]).any(axis=1)
    if not off.any():
        return float(f.shape[0])
    a = v[f[off, 1]] - v[f[off, 0]]
    b = v[f[off, 2]] - v[f[off, 0]]
    area_off = float(np.linalg.norm(np.cross(a, b), axis=1).sum())      # twice the area
    area = float(np.sum(r["piece_area2"]))
    return float(off.sum()) * area / max(area_off, 1e-300)


def target_tolerance(engine: Engine, spec: BrickSpec, pending: dict, target: int, voxel_mm: float, *,
                     progress=None, run=None) -> tuple[float, dict]:
    """The tolerance (mm) at which a bricked job is predicted to have `target` faces (see
    FACE_TARGET_SAMPLE): a probe task (bricks.probe_task) on each sample brick (its first-round seeds, pending:
    {flat brick index: seeds}) at both probe tolerances (progress: a phase advanced per probe
    brick, or None; run(fn, tasks, names): what runs the tasks, by default engine.run; a
    bricked job's :func:`run_counted`). Returns (tolerance mm, record: target,
    tolerance_mm, sample bricks, probe tolerances and their faces, the seed scale)."""
    flats = sorted(pending, key=lambda k: pending[k].size)
    cum = np.cumsum([pending[k].size for k in flats], dtype=np.float64)
    at = (np.arange(FACE_TARGET_SAMPLE) + 0.5) / FACE_TARGET_SAMPLE * cum[-1]   # equal shares of the seeds
    pick = sorted({flats[int(i)] for i in np.searchsorted(cum, at)})
    probes = [p * voxel_mm for p in FACE_TARGET_PROBE]
    # one flood and meshing per sample brick, simplified at both probe tolerances
    tasks = [(spec, spec.index(flat), pending[flat], tuple(probes)) for flat in pick]
    faces = dict.fromkeys(probes, 0.0)
    if run is None:
        def run(fn, tasks, names):
            return engine.run(fn, tasks, names=names)
    got = {}
    for i, rs in run(probe_task, tasks, [f"target-{i}" for i in range(len(tasks))]):   # one Dask key each
        got[i] = [_probe_faces(r) for r in rs]
        if progress is not None:
            progress.advance()
    for i in range(len(tasks)):          # summed in brick order: the same tolerance on any engine
        for t, x in zip(probes, got[i]):
            faces[t] += x
    scale = sum(int(k.size) for k in pending.values()) / max(1, sum(int(pending[f].size) for f in pick))
    (t0, f0), (t1, f1) = [(t, max(faces[t], 1) * scale * FACE_TARGET_JOB_GAIN) for t in probes]
    b = math.log(f1 / f0) / math.log(t1 / t0) if f1 < f0 else -1.0     # faces ~ tolerance^b, b < 0
    tol = t0 * (target / f0) ** (1.0 / b)
    tol = float(min(max(tol, probes[0] / 16), probes[1] * 16))
    return tol, {"target": int(target), "tolerance_mm": tol, "sample_bricks": len(pick),
                 "probe_mm": probes, "probe_faces": [f0, f1], "seed_scale": scale, "exponent": b}


class BrickError(ValueError):
    """A bricked job was asked for something that needs the whole mesh in one process."""


def _whole_blocks(cells: int, block: int) -> int:
    """cells rounded up to whole blocks of block cells."""
    return -(-int(cells) // block) * block


def choose_brick(resolution: int, block: int, memory_gb: float) -> int:
    """The largest brick edge (cells, a multiple of block) of BRICK_SIZES whose task fits
    memory_gb (:func:`brick_memory_gb`), at most the grid (rounded up to whole blocks)."""
    for b in BRICK_SIZES:
        b = _whole_blocks(b, block)
        if brick_memory_gb(b) <= memory_gb:
            return min(b, _whole_blocks(resolution, block))
    return block


def brick_below(resolution: int, block: int) -> int | None:
    """The largest BRICK_SIZES edge (rounded up to whole blocks) under the grid (resolution
    cells rounded up to whole blocks): a plan of several bricks; None when the grid is one
    block."""
    whole = _whole_blocks(resolution, block)
    return next((b for b in (_whole_blocks(x, block) for x in BRICK_SIZES) if b < whole), None)


@dataclass
class Bricks:
    """How a mesh job runs in bricks: engine (what runs the tasks; None: in this process),
    brick (cells per brick side, rounded up to whole blocks; None: :func:`choose_brick` for
    memory_gb per worker), cache (a folder or TaskCache keeping every finished task: an
    interrupted job run again computes only what is missing), backend ("numba" or "scalar",
    the brick tasks' flood), keep_parts (also return the brick results in stats["_parts"],
    for tests). A plan of one brick (the brick at least the grid) is the in-process job:
    :func:`one_brick_solid`, the same stages as :func:`qjulia.meshing.pipeline.mesh` without
    bricks, with all they allow; several bricks refuse what needs the whole mesh
    (:func:`refuse_unbrickable`) and run :func:`bricked_solid`."""
    engine: Engine | None = None
    brick: int | None = None
    cache: object = None
    memory_gb: float = 2.0
    backend: str = "numba"
    keep_parts: bool = False

    def edge(self, n: int, block: int) -> int:
        """The brick edge (cells, whole blocks, at most the grid rounded up to whole blocks)
        of a job on a grid of n cells per side."""
        if self.brick is None:
            return choose_brick(n, block, self.memory_gb)
        return min(_whole_blocks(self.brick, block), _whole_blocks(n, block))

    def one(self, n: int, block: int) -> bool:
        """Whether the job on a grid of n cells per side is one brick."""
        return self.edge(n, block) >= _whole_blocks(n, block)

    def refuse(self, scene: Scene, goal, *, dense: bool = False, resolution: int | None = None) -> None:
        """:func:`refuse_unbrickable` when the plan (at resolution, default mesh.resolution)
        has several bricks; one brick refuses nothing (the pipeline calls it before any work)."""
        if not self.one(int(resolution or scene.mesh.resolution), scene.mesh.block):
            refuse_unbrickable(scene, goal, dense=dense)

    def solid(self, job: MeshJob, *, dense: bool = False) -> Solid:
        """The surface stages of the job: :func:`one_brick_solid` (dense: the dense grid) for a
        plan of one brick, else :func:`bricked_solid`."""
        if self.one(job.n, job.scene.mesh.block):
            return one_brick_solid(job, self, dense=dense)
        return bricked_solid(job, self)


def refuse_unbrickable(scene: Scene, goal, *, dense: bool = False) -> None:
    """BrickError (one line, why) for what a bricked job cannot do, before any work."""
    if dense:
        raise BrickError("--dense samples the whole grid in one process")
    if scene.print.min_thickness_mm > 0 and scene.mesh.keep == "largest":
        raise BrickError(f"print.min_thickness_mm (--min-thickness-mm) with mesh.keep \"largest\": {THICKEN_WHY}; "
                         "mesh in one process or keep \"all\"")


#: why a bricked job refuses thickening with mesh.keep = "largest" (one line; thickening is a
#: field union per brick with a halo, :func:`thicken_bricks`, and a halo sees every piece the
#: one-process clean drops before thickening except which body is the largest; hollowing runs
#: as in one process: the pipeline's hollow stage on the stitched, simplified mesh in the
#: driver; a face target becomes a tolerance found on sample bricks, :func:`target_tolerance`)
THICKEN_WHY = ("the thin parts are measured on the raw mesh after every body but the largest is dropped, "
               "and which body is the largest is known only once every brick is in")


def mesh_bricked(scene: Scene, *, engine: Engine | None = None, brick: int | None = None,
                 resolution: int | None = None, simplify: bool = True, target_faces: int | None = None,
                 max_error: float | None = None,
                 max_error_mm: float | None = None, colors: bool | str = False, cache=None,
                 memory_gb: float = 2.0, progress: Reporter | None = None, iterations: int | None = None,
                 backend: str = "numba", keep_parts: bool = False, dense: bool = False) -> MeshResult:
    """:func:`qjulia.meshing.pipeline.mesh` in bricks (:class:`Bricks`; module docs), options
    as there (dense: only with a plan of one brick, several refuse it). stats: the pipeline's keys (with several bricks faces_raw counts the kept raw
    faces over all bricks and hausdorff_mm is the largest measured error of a brick or seam
    pass, both ways; with one brick both are the in-process job's) and "bricks": brick edge,
    counts of tasks computed and taken from the cache, rounds, seam vertices, peak RSS per
    process (one brick: :func:`one_brick_solid`)."""
    return mesh(scene, resolution=resolution, simplify=simplify, target_faces=target_faces, max_error=max_error,
                max_error_mm=max_error_mm,
                colors=colors, progress=progress, iterations=iterations, dense=dense,
                bricks=Bricks(engine, brick, cache, memory_gb, backend, keep_parts))


#: the halo of a thin task past the longest chord that counts and the balls' reach: voxels
#: (a vertex's normal needs its one ring; a core point within reach of a block's far sample
#: layer changes it)
THIN_HALO_EXTRA_VOX = 3.0


def thin_halo(limit: float, h: float) -> float:
    """How far (scene units) past a brick its thin task's raw mesh must reach for a limit
    (scene units): a core point that can change the brick's samples lies within the balls'
    reach (:func:`qjulia.meshing.thickening.thicken_reach`) and a voxel of them, its vertex
    within limit / 2 of it, and the chord of that vertex (shorter than limit) within limit
    of the vertex; THIN_HALO_EXTRA_VOX voxels more."""
    from ..meshing.thickening import thicken_radius, thicken_reach
    return thicken_reach(thicken_radius(limit, h), h) + 1.5 * limit + THIN_HALO_EXTRA_VOX * h


def thicken_bricks(job: MeshJob, spec: BrickSpec, survey: list, run_tasks) -> tuple[list, dict]:
    """Thickening in bricks (the one-process thicken stage, :func:`qjulia.meshing.thickening.thicken_thin`,
    made local): from the survey rounds' results survey [(flat, round, result)] (every
    brick's active sub-blocks), (1) a thin task per brick (:func:`qjulia.distributed.bricks.thin_task`)
    measures the wall thickness of the vertices it owns on the raw mesh of the brick and a
    halo (:func:`thin_halo` of an upper bound of the limit, from the active sub-blocks'
    extent); (2) the driver fixes the limit from the owned vertices' extent (the raw
    mesh's, as the one-process thicken stage does) and gathers the thin-core points; (3) a thick task
    per brick that holds surface or lies within the balls' reach of a core point
    (:func:`qjulia.distributed.bricks.thick_task`) meshes the smooth union of the field and the
    balls in its box and simplifies. Every sample's value depends only on its global index and
    the core points within reach, so neighbouring bricks agree on the samples they share.
    run_tasks: the job's task runner (name, cache, phase). Returns the thick tasks' results
    [(flat, 0, result)] and the thicken record (limit_mm, thickened, core_points, radius_mm,
    per_brick, halo_cells, owned_vertices; _radius and _volume_before in scene units)."""
    from ..meshing import printprep
    from ..meshing.thickening import thicken_limit, thicken_radius, thicken_reach
    scene, grid, rep = job.scene, job.grid, job.rep
    pr, ms = scene.print, scene.mesh
    h, ns, nbr, sb = grid.h, spec.ns, spec.bricks_per_axis, spec.bs // 2
    by_brick: dict[int, list] = {}
    for flat, _, r in survey:
        by_brick.setdefault(flat, []).append(r["active_keys"])
    act = {flat: np.unique(np.concatenate(ks)) for flat, ks in by_brick.items()}
    act = {flat: ks for flat, ks in act.items() if ks.size}
    allk = np.unique(np.concatenate(list(act.values()))) if act else np.zeros(0, np.int64)
    subs = _keys_to_subs(spec, allk)
    info = {"limit_mm": pr.min_thickness_mm, "thickened": False, "core_points": 0, "per_brick": True}
    if not allk.size:
        info.update(_radius=None, _volume_before=0.0)
        return [], info
    # an upper bound of the limit: the raw mesh lies in the active sub-blocks
    ext_hi = float(((subs.max(axis=0) - subs.min(axis=0) + 1) * sb).max()) * h
    upto = thicken_limit(pr.min_thickness_mm, pr.size_mm, pr.size_mm / ext_hi)
    hs = int(math.ceil(thin_halo(upto, h) / (sb * h)))
    idx_of = {flat: spec.index(flat) for flat in act}
    nb = -(-hs // spec.per)       # the bricks a halo reaches into, each way
    names, tasks = [], []
    for flat in sorted(act):
        lo, hi = spec.box(idx_of[flat])
        i0 = np.maximum(np.asarray(idx_of[flat]) - nb, 0)
        i1 = np.minimum(np.asarray(idx_of[flat]) + nb, nbr - 1)
        cand = [act[f] for f in ((i * nbr + j) * nbr + k for i in range(i0[0], i1[0] + 1)
                                 for j in range(i0[1], i1[1] + 1) for k in range(i0[2], i1[2] + 1)) if f in act]
        ck = np.unique(np.concatenate(cand))
        cs = _keys_to_subs(spec, ck)
        ks = ck[np.all((cs >= np.maximum(lo - hs, 0)) & (cs < np.minimum(hi + hs, ns)), axis=1)]
        names.append(f"thin-{flat:07d}-{digest({'keys': ks, 'upto': upto})[:16]}.npz")
        tasks.append((spec, idx_of[flat], ks, upto, {"keep": ms.keep, "min_faces": ms.min_component_faces,
                                                     "voids": pr.keep_voids}))
    ph = rep.phase("thin", total=len(tasks), unit="brick")
    thin = run_tasks(_thin_call, names, tasks, ph, "thin task")
    thin = [thin[nm] for nm in names]
    boxes = np.stack([r["box"] for r in thin])
    lo_v, hi_v = boxes[:, 0].min(axis=0), boxes[:, 1].max(axis=0)
    ext = float((hi_v - lo_v).max())
    limit = min(thicken_limit(pr.min_thickness_mm, pr.size_mm, pr.size_mm / ext), upto)
    core = printprep.thin_core(np.concatenate([r["vertices"] for r in thin]),
                               np.concatenate([r["normals"] for r in thin]),
                               np.concatenate([r["thickness"] for r in thin]), limit)
    radius = thicken_radius(limit, h)
    reach = thicken_reach(radius, h)
    info.update(thickened=bool(core.shape[0]), core_points=int(core.shape[0]), _radius=radius,
                halo_cells=hs * sb, owned_vertices=int(sum(int(r["owned"]) for r in thin)),
                _volume_before=abs(float(sum(float(r["vol6"]) for r in thin))) / 6.0)
    # the bricks to mesh: those with surface and those the balls reach into
    todo = set(act)
    if core.shape[0]:
        near = printprep.blocks_near(core, reach + h, grid.lo, h, spec.bs, grid.n)
        todo |= {int(x) for x in np.unique(bricks_of(spec, (near[:, 0] * ns + near[:, 1]) * ns + near[:, 2]))}
    names, tasks = [], []
    for flat in sorted(todo):
        idx = spec.index(flat)
        lo, hi = spec.box(idx)
        blo = grid.lo + lo * sb * h - (reach + 3 * h)
        bhi = grid.lo + hi * sb * h + (reach + 3 * h)
        c = core[np.all((core >= blo) & (core <= bhi), axis=1)]     # more would change nothing
        ks = act.get(flat, np.zeros(0, np.int64))
        names.append(f"thick-{flat:07d}-{digest(ks)[:16]}-{digest(c)[:16]}.npz")
        tasks.append((spec, idx, ks, c, radius))
    ph = rep.phase("thicken", total=len(tasks), unit="brick")
    got = run_tasks(thick_task, names, tasks, ph, "brick")
    return [(flat, 0, got[nm]) for flat, nm in zip(sorted(todo), names)], info


def _thin_call(spec, index, keys, upto, kw):
    """:func:`qjulia.distributed.bricks.thin_task` with its keyword options as one argument."""
    return thin_task(spec, index, keys, upto, **kw)


def run_counted(engine: Engine, fn, kind: str, tasks: list, names: list, compiled: dict, costs=None,
                cap: float = math.inf):
    """engine.run(fn, tasks, names=names): (index, result) as each finishes. On a cluster each
    task counts what its worker compiled (added to compiled: kernels, cpu_seconds), and while
    the engine has not run a task of this kind yet (engine.warm_kinds: the numba cache may be
    cold for its kernels, whatever other kinds found) one task of the kind (the middle one of
    the order given: a typical one, not the first and largest) runs alone, so that one worker
    compiles the kernels and writes them to the shared on-disk cache and the others load them
    instead of every worker compiling them at once; the kernels are cached from then on.
    Once a lone task compiled nothing (engine.cache_warm: the on-disk cache was warm, as on
    every run after the first) no later kind runs alone: a warm job keeps its workers busy
    (a kind whose kernels are still missing then compiles on several workers at once, the
    old cost in CPU, not in wall time). costs: (N,) estimated cost of each task (None: each
    its own Dask task): on a cluster of several workers the tasks are bundled in the order
    given, consecutive ones into one Dask task (:func:`qjulia.distributed.engine.guided_groups`,
    at most cap of cost a bundle), which saves the driver its per-task CPU; results come one
    by one all the same."""
    if not engine.distributed:
        yield from engine.run(fn, tasks, names=names)
        return
    warm = getattr(engine, "warm_kinds", set())
    call = update_wrapper(partial(counting_compiles, partial(each, fn)), fn)   # the task's name, as an engine sees it
    order = list(range(len(tasks)))
    batches = [order]
    alone = engine.workers > 1 and len(tasks) > 1 and kind not in warm and not getattr(engine, "cache_warm", False)
    if alone:
        tasks = list(tasks)            # tasks made as they are taken (bricks.Tasks): all of them now
        lone = order.pop(len(order) // 2)
        batches = [[lone], order]
    for b, batch in enumerate(batches):
        # tasks as given where they run in their order (made one by one as the engine submits them)
        todo = iter(tasks if len(batches) == 1 else [tasks[i] for i in batch])
        sizes = [1] * len(batch) if costs is None else guided_groups([costs[i] for i in batch], engine.workers, cap=cap)
        starts = np.cumsum([0] + sizes)
        bundles = Tasks(len(sizes), ((list(islice(todo, m)),) for m in sizes))
        labels = [names[batch[s]] + (f"+{m - 1}" if m > 1 else "") for s, m in zip(starts, sizes)]
        for g, r in engine.run(call, bundles, names=labels):
            rs, kernels, cpu = r
            compiled["kernels"] += int(kernels)
            compiled["cpu_seconds"] += float(cpu)
            if alone and b == 0 and int(kernels) == 0:
                engine.cache_warm = True
            for j, x in enumerate(rs):
                yield batch[starts[g] + j], x
        warm.add(kind)


#: the Solid fields a one-brick task's cached result holds as arrays (the rest: JSON, "meta")
_SOLID_ARRAYS = ("vertices", "faces")


def one_brick_solid(job: MeshJob, bricks: Bricks, *, dense: bool = False) -> Solid:
    """A bricked job whose plan is one brick: the in-process job's surface stages
    (:func:`qjulia.meshing.stages.brick.one_brick`, in this process whatever the engine:
    the stages report on the job's reporter; a cluster the caller started is not used), as
    one brick task that the cache keeps (the Solid, its raw mesh, the warnings the stages
    gave and the task's CPU seconds; a job run again takes it from there; a damaged entry is
    computed again, as a miss). stats["bricks"] as :func:`bricked_solid`'s: one brick task,
    no seed tasks, engine "in process (one brick)" (", not on <the engine>" when one was
    given), workers 0 (no worker ran a task), one_brick True."""
    engine = bricks.engine or InProcess()
    scene, goal = job.scene, job.goal
    b = bricks.edge(job.n, scene.mesh.block)
    key = {"scene": scene.to_dict(), "resolution": job.n, "iterations": job.iterations, "level": job.level,
           "block": scene.mesh.block, "brick": b, "one_brick": True, "dense": bool(dense),
           "goal": {k: getattr(goal, k) for k in ("simplify", "target_faces", "max_error", "max_error_mm", "engine")}}
    tc = bricks.cache if isinstance(bricks.cache, TaskCache) else TaskCache(bricks.cache, "mesh", key)
    name = "one-brick.npz"
    computed = {"seed": 0, "brick": 0}
    t0 = time.perf_counter()
    r = tc.load_arrays(name)
    got = _unpack_solid(r)
    if got is not None:
        s, said, cpu = got
        job.warnings.extend(said)
    else:
        if r is not None:
            tc.hits -= 1                  # a damaged entry: a miss, computed again
        w0 = len(job.warnings)
        c0 = time.process_time()
        s = one_brick(job, dense=dense)
        cpu = time.process_time() - c0
        computed["brick"] = 1
        if tc.enabled:
            tc.store(name, pack_arrays(_pack_solid(s, job.warnings[w0:], cpu)))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    where = "in process (one brick)" + (f", not on {engine.describe}" if engine.distributed else "")
    s.extra["bricks"] = {
        "brick": b, "bricks_per_axis": 1, "engine": where, "workers": 0,
        "seed_tasks": 0, "brick_tasks": 1, "rounds": 1, "computed": computed, "cached": tc.hits,
        "worker_compile": {"kernels": 0, "cpu_seconds": 0.0}, "seam_vertices": 0, "seam": None, "estimate": None,
        "face_target": None, "brick_seconds": [time.perf_counter() - t0], "brick_cpu_seconds": [cpu],
        "brick_seeds": [int(s.sample.get("active_blocks", 0))], "peak_rss_mb": {"driver": rss}, "one_brick": True,
    }
    return s


def _pack_solid(s: Solid, warnings: list, cpu_seconds: float) -> dict:
    """A Solid as arrays for the task cache: vertices, faces, raw_vertices / raw_faces (when
    kept), and "meta": every other field, the warnings and the task's CPU seconds (the
    process_time of computing it), as JSON bytes (uint8)."""
    meta = {k: v for k, v in s.__dict__.items() if k not in _SOLID_ARRAYS and k != "raw"}
    out = {k: getattr(s, k) for k in _SOLID_ARRAYS}
    if s.raw is not None:
        out["raw_vertices"], out["raw_faces"] = s.raw
    out["meta"] = np.frombuffer(json_bytes({"solid": meta, "warnings": list(warnings),
                                            "cpu_seconds": float(cpu_seconds)}), np.uint8)
    return out


def _unpack_solid(r: dict | None) -> tuple[Solid, list, float] | None:
    """(the Solid, the warnings, the CPU seconds) of a :func:`_pack_solid` record; None when
    r is None or not such a record (damaged: a miss)."""
    if r is None:
        return None
    try:
        meta = json.loads(bytes(r["meta"]).decode())
        fields = dict(meta["solid"])
        if fields.get("dust_note") is not None:
            fields["dust_note"] = tuple(fields["dust_note"])
        raw = (r["raw_vertices"], r["raw_faces"]) if "raw_vertices" in r else None
        return (Solid(r["vertices"], r["faces"], raw=raw, **fields), list(meta["warnings"]),
                float(meta["cpu_seconds"]))
    except (KeyError, ValueError, TypeError, AttributeError, UnicodeDecodeError):
        return None


def bricked_solid(job: MeshJob, bricks: Bricks) -> Solid:
    """The stages sample .. simplify of :func:`qjulia.meshing.pipeline.mesh`, brick by brick
    (module docs): seed tasks, brick tasks in rounds, the stitch; a Solid for the later
    stages. Phases: seed, brick, stitch."""
    engine = bricks.engine or InProcess()
    scene, grid, rep, lap = job.scene, job.grid, job.rep, job.lap
    ms = scene.mesh
    n, level, P, it = job.n, job.level, job.P, job.iterations
    backend = bricks.backend
    bs = ms.block
    b = bricks.edge(n, bs)
    spacing = line_spacing(n, bs)
    lines = 3 * lines_per_axis(n, spacing)
    parts_n = max(1, min(-(-lines // LINES_PER_TASK) if lines else 1, 64))
    if engine.workers > 1 and lines >= 2 * engine.workers * 1000:
        parts_n = max(parts_n, 2 * engine.workers)
    spec = BrickSpec(tuple(float(x) for x in grid.lo), float(grid.h), n, tuple(float(x) for x in P), float(level),
                     bs, b, step_scale=0.25 if job.dust else 0.5, spacing=spacing, backend=backend, line_parts=parts_n)
    goal = job.goal
    key = {"scene": scene.to_dict(), "resolution": n, "iterations": it, "level": level, "block": bs, "brick": b,
           "backend": backend, "simplify": bool(goal.simplify), "max_error": goal.max_error,
           "max_error_mm": goal.max_error_mm}
    cache = bricks.cache
    tc = cache if isinstance(cache, TaskCache) else TaskCache(cache, "mesh", key)
    computed = {"seed": 0, "brick": 0}
    # what the workers compiled (kernels, CPU-s; their own processes, not this one's tally)
    worker_compile = {"kernels": 0, "cpu_seconds": 0.0}

    def dispatch(fn, kind, tasks, names, costs=None):
        return run_counted(engine, fn, kind, tasks, names, worker_compile, costs, BUNDLE_MAX_S)

    def run_tasks(fn, names, tasks, ph, what, costs=None):
        """Results by name: from the cache, else computed (:func:`dispatch`, costs: the
        estimated CPU seconds of each task or None; cached as they arrive). In this process
        each task says when it starts (a phase note: a long brick shows before it ends);
        elsewhere the reporter's heartbeat shows the phase is running."""
        out = {}
        todo = []
        for i, (name, args) in enumerate(zip(names, tasks)):
            r = tc.load_arrays(name)
            if r is None:
                todo.append((name, args, None if costs is None else costs[i]))
            else:
                out[name] = r
                ph.advance()
        call = fn
        if not engine.distributed:
            def call(*args):
                ph.note(f"{what} {ph.done + 1} of {ph.total} running")
                return fn(*args)
        kind = names[0].split("-")[0] if names else ""
        for i, r in dispatch(call, kind, [a for _, a, _ in todo], [nm.split(".")[0] for nm, _, _ in todo],
                             None if costs is None else [c for _, _, c in todo]):
            name = todo[i][0]
            if tc.enabled:
                tc.store(name, pack_arrays(r))
            computed[kind] = computed.get(kind, 0) + 1
            out[name] = r
            ph.advance()
        return out

    # 1. seeds: the global line set in parts
    ph = rep.phase("seed", total=parts_n, unit="task")
    seeds_res = run_tasks(seed_task, [f"seed-{k:04d}.npz" for k in range(parts_n)],
                          [(spec, k) for k in range(parts_n)], ph, "seed task")
    seeds = np.unique(np.concatenate([r["keys"] for r in seeds_res.values()]))
    line_evals = int(sum(int(r["evals"]) for r in seeds_res.values()))
    boxes = np.stack([r["box"] for r in seeds_res.values()])
    found = boxes[:, 1, 0] >= boxes[:, 0, 0]
    lap("seed")
    # the raw extent, from below (conservative mm scale): sign changes span at least this
    if found.any():
        ext = float((boxes[found, 1].max(axis=0) - boxes[found, 0].min(axis=0)).max() - 3) * grid.h
    else:
        ext = 0.0
    k_mm = scene.print.size_mm / max(ext, grid.h)
    target, tol_mm, default_tol = goal.resolve(scene, grid.h, k_mm)
    spec = BrickSpec(**{**spec.__dict__, "tolerance_mm": tol_mm, "k_mm": k_mm,
                        "skip_above": repair.MIN_GAIN if default_tol else 1.0})
    # 2. bricks, in rounds until no flood crosses into a brick that has not seen it
    pending = {}
    if seeds.size:
        fb = bricks_of(spec, seeds)
        order = np.argsort(fb, kind="stable")
        cut = np.flatnonzero(np.r_[True, fb[order][1:] != fb[order][:-1], True])
        for a, c in zip(cut[:-1], cut[1:]):
            pending[int(fb[order][a])] = seeds[order][a:c]
    nbr = spec.bricks_per_axis
    face_target = None
    if target > 0 and pending:
        tph = rep.phase("target", total=min(FACE_TARGET_SAMPLE, len(pending)), unit="brick")
        tol_mm, face_target = target_tolerance(engine, spec, pending, target, grid.h * k_mm, progress=tph,
                                               run=lambda fn, tasks, names: dispatch(fn, "target", tasks, names))
        spec = BrickSpec(**{**spec.__dict__, "tolerance_mm": tol_mm})
        key["target_tolerance_mm"] = tol_mm
        tc = cache if isinstance(cache, TaskCache) else TaskCache(cache, "mesh", key)
        lap("target")
    ph = rep.phase("brick", total=len(pending), unit="brick")
    est = estimate([int(ks.size) for ks in pending.values()], engine.workers)
    ph.note(f"estimate: {est['bricks']} bricks of {b} cells, about {est['seconds']:.0f} s on {engine.workers} free "
            f"core{'s' if engine.workers > 1 else ''} and {est['worker_gb']:.2f} GB per worker process")
    results = []          # (flat, round, result)
    visited: dict[int, set] = {}
    rounds = 0
    thick = scene.print.min_thickness_mm > 0
    # a thickened job floods first (the survey: each brick's active sub-blocks), then thickens
    round_spec = BrickSpec(**{**spec.__dict__, "survey": True}) if thick else spec
    while pending:
        names, tasks, flats = [], [], []
        # the fullest bricks first (by seeds: the engine starts tasks in the order given, so
        # the longest do not come last)
        for flat, ks in sorted(pending.items(), key=lambda x: (-x[1].size, x[0])):
            idx = spec.index(flat)
            names.append(f"{'survey' if thick else 'brick'}-{flat:07d}-{digest(ks)[:16]}.npz")
            tasks.append((round_spec, idx, ks))
            flats.append(flat)
        got = run_tasks(brick_task, names, tasks, ph, "brick",
                        [BUNDLE_S_PER_BRICK + BUNDLE_S_PER_SEED * t[2].size for t in tasks])
        outgoing = []
        for name, flat in zip(names, flats):
            r = got[name]
            results.append((flat, rounds, r))
            visited.setdefault(flat, set()).update(r["visited"].tolist())
            outgoing.append(r["outgoing"])
        pending = new_seeds(spec, np.concatenate(outgoing) if outgoing else np.zeros(0, np.int64), visited)
        rounds += 1
        if pending:
            ph(ph.done, ph.total + len(pending))
    thick_info = None
    if thick:
        results, thick_info = thicken_bricks(job, spec, results, run_tasks)
    lap("brick")
    results.sort(key=lambda x: (x[0], x[1]))
    parts = [r for _, _, r in results]
    rep.phase("stitch", total=len(parts), unit="brick")
    st = stitch(parts, keep=ms.keep, min_faces=ms.min_component_faces, voids=scene.print.keep_voids)
    noncap = int(sum(int(p["noncap"]) for p in parts))
    de_evals = line_evals + int(sum(int(p["de_evals"]) for p in parts))
    simplified = any(bool(p["simplified"]) for p in parts)
    haus = np.max(np.stack([p["hausdorff"] for p in parts]), axis=0) if parts else np.zeros(2)
    rss = {}
    for p in parts:
        rss[int(p["pid"])] = max(rss.get(int(p["pid"]), 0.0), float(p["peak_rss_mb"]))
    brick_s = [float(p["seconds"]) for p in parts]
    brick_cpu = [float(p["cpu_seconds"]) if "cpu_seconds" in p else float("nan") for p in parts]
    brick_seeds = [int(p["seeds"]) for p in parts]
    lap("stitch")
    seam = None
    if tol_mm is not None and st.band is not None:
        ph = rep.phase("seam", unit="cube")

        def run_seam(fn, tasks):   # the cubes of every round, counted as they finish
            base = ph.done
            ph(base, base + len(tasks))
            for i, r in dispatch(fn, "seam", tasks, [f"seam-{base + j:05d}" for j in range(len(tasks))],
                                 getattr(tasks, "costs", None)):
                ph.advance()
                yield i, r
        seam = seam_pass(st, parts, spec, run=run_seam)
        simplified = simplified or seam["simplified"]
        if seam["simplified"]:
            haus = np.maximum(haus, np.asarray(seam["hausdorff"], np.float64))
        lap("seam")
    kept_parts = [r for _, _, r in results] if bricks.keep_parts else None
    del parts, results
    if st.faces.shape[0] == 0:
        raise no_surface(job, cap_only=False)
    if noncap == 0:
        raise no_surface(job, cap_only=True)
    rss[-1] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # the driver
    # one gate, on what is written: the stitched mesh keeps the bricks' component count
    # unless simplification ran (then it is recounted)
    s = Solid(st.vertices, st.faces, None if simplified else st.kept, None, st.volume, "the stitched bricks", k_mm,
              st.degenerate_removed, st.kept, st.dropped, st.voids_dropped, st.raw_faces,
              {"de_evals": de_evals, "active_blocks": 0, "dense": False},
              simplify={"max_error_mm": tol_mm, "per_brick": True, "k_mm": k_mm,
                        **({"target_faces": int(target)} if target > 0 else {})}, simplified=simplified,
              tolerance_mm=tol_mm, hausdorff_mm=[float(x) for x in haus] if simplified else None,
              dust_note=(st.bodies, st.voids, st.kept) if job.dust else None)
    s.n_simplified = int(st.faces.shape[0])
    if thick_info is not None:
        thick_info["volume_after"] = st.volume
        r = thick_info.pop("_radius")     # in mm at the thickened mesh's scale, as one process says it
        thick_info["radius_mm"] = None if r is None else r * scene.print.size_mm / float(np.ptp(st.vertices, axis=0).max())
        vb = thick_info.pop("_volume_before")
        thick_info["volume_before"] = vb
        thick_info["volume_added"] = (st.volume - vb) / vb if vb > 0 else None
        s.thicken = thick_info
    s.extra["bricks"] = {
        "brick": b, "bricks_per_axis": nbr, "engine": engine.describe, "workers": engine.workers,
        "seed_tasks": parts_n, "brick_tasks": len(brick_s), "rounds": rounds,
        "computed": dict(computed), "cached": tc.hits, "worker_compile": dict(worker_compile), "seam_vertices": st.seam_vertices,
        "seam": seam, "estimate": est, "face_target": face_target, "brick_seconds": brick_s, "brick_cpu_seconds": brick_cpu, "brick_seeds": brick_seeds, "peak_rss_mb": {("driver" if k == -1 else str(k)): v for k, v in rss.items()},
    }
    if kept_parts is not None:
        s.extra["_parts"] = kept_parts
    return s
