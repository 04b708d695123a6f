"""The bricked mesh job: :func:`mesh_bricked`, the out-of-core twin of :func:`qjulia.meshing.pipeline.mesh`.

Phases (Reporter): (detail), seed (tasks: parts of the seed lines), brick (tasks: bricks and
their follow-up rounds, see :mod:`qjulia.distributed.bricks`), stitch, check, (colors). The
driver holds the seeds, the brick results as they arrive (simplified, when a tolerance
applies) and the stitched mesh, never the raw full-resolution mesh (unless no
simplification was asked for).

The result is a :class:`qjulia.meshing.pipeline.MeshResult` like the single-process
pipeline's (millimetres, bed at z = 0, the manifold gate passed), so saving, the sidecar and
validation are the same. Without simplification the mesh is the single-process mesh: the
same grid-edge vertices and faces (positions equal up to scikit-image's float32 rounding of
its atlas coordinates, < 3e-4 voxel).
"""
from __future__ import annotations

import logging
import resource
import time

import numpy as np

from ..io.progress import Reporter, phase_clock, reporter
from ..meshing import repair
from ..meshing.pipeline import (MeshResult, cut_flat_base, dust_warning, mesh_colors, mesh_grid, mesh_setup,
                                print_reports,
                                to_print_mm)
from ..meshing.sampling import line_spacing
from ..scene import Scene
from .bricks import (LINES_PER_TASK, BrickSpec, brick_task, bricks_of, lines_per_axis, new_seeds, seed_task,
                     stitch)
from .cache import TaskCache, digest, pack_arrays
from .engine import Engine, InProcess

__all__ = ["mesh_bricked", "choose_brick", "brick_memory_gb", "BrickError"]

log = logging.getLogger(__name__)

#: measured peak memory of a brick task on examples/classic.toml: about BRICK_BYTES_PER_CELL2
#: bytes per cell of brick cross-section (the surface in a brick grows with its area), plus the
#: worker's own footprint WORKER_BASE_GB
BRICK_BYTES_PER_CELL2 = 6000.0
WORKER_BASE_GB = 0.35
#: brick edges tried by choose_brick, largest first
BRICK_SIZES = (512, 384, 256, 192, 128, 96, 64, 32, 16, 8)


class BrickError(ValueError):
    """A bricked job was asked for something that needs the whole mesh in one process."""


def brick_memory_gb(brick: int) -> float:
    """Estimated peak memory (GB) of a worker running a brick task of `brick` cells per side."""
    return WORKER_BASE_GB + BRICK_BYTES_PER_CELL2 * brick * brick / 1e9


def choose_brick(resolution: int, block: int, memory_gb: float) -> int:
    """The largest brick edge (cells, a multiple of block) of BRICK_SIZES whose task fits
    memory_gb (:func:`brick_memory_gb`), at most the grid (rounded up to whole blocks)."""
    whole = -(-resolution // block) * block
    for b in BRICK_SIZES:
        b = -(-b // block) * block
        if brick_memory_gb(b) <= memory_gb:
            return min(b, whole)
    return block


def _tolerance(scene: Scene, grid, k_mm: float, *, max_error, max_error_mm, simplify: bool):
    """(tolerance in mm or None, default: the default tolerance applies) as the pipeline decides it."""
    ms = scene.mesh
    if not simplify:
        return None, False
    if max_error is not None:
        return float(max_error) * grid.h * k_mm, False
    if max_error_mm is not None:
        return float(max_error_mm), False
    if ms.target_faces > 0:
        raise BrickError("mesh.target_faces: a face target needs the whole mesh in one process; a bricked job "
                         "simplifies to an error bound (mesh.max_error, --max-error, print.tolerance_mm)")
    if ms.max_error > 0:
        return ms.max_error * grid.h * k_mm, False
    return (scene.print.tolerance_mm if scene.print.tolerance_mm > 0 else None), True


def mesh_bricked(scene: Scene, *, engine: Engine | None = None, brick: int | None = None,
                 resolution: int | None = None, simplify: bool = True, max_error: float | None = None,
                 max_error_mm: float | None = None, colors: bool | str = False, cache=None,
                 memory_gb: float = 2.0, progress: Reporter | None = None, iterations: int | None = None,
                 backend: str = "numba", keep_parts: bool = False) -> MeshResult:
    """Mesh the scene's iso-surface in bricks (module docs); options as
    :func:`qjulia.meshing.pipeline.mesh` where they apply.

    engine: what runs the tasks (default in-process); brick: cells per brick side (rounded
    up to whole blocks; default :func:`choose_brick` for memory_gb per worker); cache: a
    folder that keeps every finished task (:class:`qjulia.distributed.cache.TaskCache`),
    so an interrupted job run again computes only what is missing. Simplification: the
    first of max_error (voxels), max_error_mm, mesh.max_error, print.tolerance_mm that
    applies, bound both ways per brick (a face target needs the whole mesh: BrickError);
    with the default tolerance a brick is left raw when the error model predicts more than
    repair.MIN_GAIN of its faces (as in one process), but raw meshes of any size are
    simplified (the work is split). Raises repair.MeshError like the pipeline.

    stats: the pipeline's keys (faces_raw counts the kept raw faces over all bricks;
    hausdorff_mm is the largest per-brick measured error, a bound of the whole mesh's, both
    ways) and "bricks": brick edge, counts of tasks computed and taken from the cache,
    rounds, seam vertices, peak RSS per process. keep_parts: also return the brick results
    in stats["_parts"] (tests).
    """
    engine = engine or InProcess()
    rep = reporter(progress)
    tic = time.perf_counter()
    phase, lap = phase_clock(tic)

    ms = scene.mesh
    n = int(resolution or ms.resolution)
    grid = mesh_grid(scene, n)
    _tolerance(scene, grid, 1.0, max_error=max_error, max_error_mm=max_error_mm, simplify=simplify)  # BrickError first
    if scene.print.min_thickness_mm > 0 or scene.print.hollow_mm > 0:
        raise BrickError("print.min_thickness_mm / print.hollow_mm (--min-thickness-mm, --hollow) work on the whole "
                         "mesh in one process; a bricked job cannot thicken or hollow")
    level, warnings, it, auto, P, dust = mesh_setup(scene, grid, iterations=iterations, rep=rep)
    lap("detail")
    bs = ms.block
    whole = -(-n // bs) * bs
    b = choose_brick(n, bs, memory_gb) if brick is None else min(-(-int(brick) // bs) * bs, whole)
    spacing = line_spacing(n, bs)
    lines = 3 * lines_per_axis(n, spacing)
    parts_n = max(1, min(-(-lines // LINES_PER_TASK) if lines else 1, 64))
    if engine.workers > 1 and lines >= 2 * engine.workers * 1000:
        parts_n = max(parts_n, 2 * engine.workers)
    spec = BrickSpec(tuple(float(x) for x in grid.lo), float(grid.h), n, tuple(float(x) for x in P), float(level),
                     bs, b, step_scale=0.25 if dust else 0.5, spacing=spacing, backend=backend, line_parts=parts_n)
    key = {"scene": scene.to_dict(), "resolution": n, "iterations": it, "level": level, "block": bs, "brick": b,
           "backend": backend, "simplify": bool(simplify), "max_error": max_error, "max_error_mm": max_error_mm}
    tc = cache if isinstance(cache, TaskCache) else TaskCache(cache, "mesh", key)
    computed = {"seed": 0, "brick": 0}

    def run_tasks(fn, names, tasks, ph, what):
        """Results by name: from the cache, else computed (and cached as they arrive). In this
        process each task says when it starts (a phase note: a long brick shows before it
        ends); elsewhere the reporter's heartbeat shows the phase is running."""
        out = {}
        todo = []
        for name, args in zip(names, tasks):
            r = tc.load_arrays(name)
            if r is None:
                todo.append((name, args))
            else:
                out[name] = r
                ph.advance()
        call = fn
        if not engine.distributed:
            def call(*args):
                ph.note(f"{what} {ph.done + 1} of {ph.total} running")
                return fn(*args)
        for i, r in engine.run(call, [a for _, a in todo], names=[nm.split(".")[0] for nm, _ in todo]):
            name = todo[i][0]
            if tc.enabled:
                tc.store(name, pack_arrays(r))
            computed[name.split("-")[0]] += 1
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
    tol_mm, default_tol = _tolerance(scene, grid, k_mm, max_error=max_error, max_error_mm=max_error_mm,
                                     simplify=simplify)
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
    ph = rep.phase("brick", total=len(pending), unit="brick")
    results = []          # (flat, round, result)
    visited: dict[int, set] = {}
    rounds = 0
    while pending:
        names, tasks, flats = [], [], []
        for flat, ks in sorted(pending.items()):
            idx = (flat // (nbr * nbr), (flat // nbr) % nbr, flat % nbr)
            names.append(f"brick-{flat:07d}-{digest(ks)[:16]}.npz")
            tasks.append((spec, idx, ks))
            flats.append(flat)
        got = run_tasks(brick_task, names, tasks, ph, "brick")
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
    lap("brick")
    results.sort(key=lambda x: (x[0], x[1]))
    parts = [r for _, _, r in results]
    rep.phase("stitch", total=len(parts), unit="brick")
    st = stitch(parts, keep=ms.keep, min_faces=ms.min_component_faces, voids=scene.print.keep_voids)
    noncap = int(sum(int(p["noncap"]) for p in parts))
    de_evals = line_evals + int(sum(int(p["de_evals"]) for p in parts))
    simplified = any(bool(p["simplified"]) for p in parts)
    haus = np.max(np.stack([p["hausdorff"] for p in parts]), axis=0) / k_mm if parts else np.zeros(2)
    rss = {}
    for p in parts:
        rss[int(p["pid"])] = max(rss.get(int(p["pid"]), 0.0), float(p["peak_rss_mb"]))
    brick_s = [float(p["seconds"]) for p in parts]
    if not keep_parts:
        del parts, results
    lap("stitch")
    if st.faces.shape[0] == 0:
        raise repair.MeshError(f"no surface in bounds (half-size {grid.n * grid.h / 2:.4g}, level {level:.4g}): "
                               "the field has one sign everywhere")
    if noncap == 0:
        raise repair.MeshError(f"no surface in bounds: level {level:.4g} encloses the whole box "
                               f"(half-size {grid.n * grid.h / 2:.4g}); only the cap at the bounds was found")
    v, f = st.vertices, st.faces
    # one gate, on what is written (as the single-process pipeline): the stitched mesh keeps
    # the bricks' component count unless simplification ran (then it is recounted)
    components, last = (None if simplified else st.kept), "the stitched bricks"
    cut_scene = None
    pr = scene.print
    if pr.flat_base:   # in scene units, before the scale, as the single-process pipeline cuts it
        cb = cut_flat_base(v, f, level)
        v, f, components, last = cb.vertices, cb.faces, cb.kept, "the flat-based mesh"
        cut_scene = float(v[:, 2].min())
    vm, scale, offset = to_print_mm(v, pr.size_mm)
    del v
    rep.phase("check", total=f.shape[0], unit="face")
    v32 = vm.astype(np.float32)
    f = np.ascontiguousarray(f, np.int32)
    check, gate = repair.export_gate(v32, f, components=components, what=last, manifold=scene.mesh.manifold_gate)
    area_mm, volume_mm = check.area, check.volume
    lap("check")
    rep.phase("report", total=vm.shape[0], unit="vertex")
    thickness, contact, t_all = print_reports(vm, f, pr, every=colors == "thickness", warnings=warnings)
    sh = repair.shells(vm, f)
    if dust:
        warnings.append(dust_warning(st.bodies, st.voids, st.kept, sh["genus_bodies"], level, grid.h))
    lap("report")
    col = None
    if colors:
        rep.phase("colors", total=vm.shape[0], unit="vertex")
        col = mesh_colors(scene, vm, scale, offset, P, colors, t_all)
        lap("colors")
    rss[-1] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # the driver
    stats = {
        "elapsed_s": time.perf_counter() - tic,
        "phase_s": phase,
        "resolution": n,
        "iterations": it,
        "level": level,
        "voxel": grid.h,
        "bounds_half": grid.n * grid.h / 2,
        "de_evals": de_evals,
        "dense_evals": int(grid.dense_samples),
        "eval_fraction": de_evals / grid.dense_samples,
        "dense": False,
        "faces_raw": st.raw_faces,
        "faces": int(f.shape[0]),
        "vertices": int(vm.shape[0]),
        "degenerate_removed": st.degenerate_removed,
        "components_kept": st.kept,
        "components_dropped": st.dropped,
        "components": check.components,
        "bodies": sh["bodies"],
        "voids": sh["voids"],
        "voids_dropped": st.voids_dropped,
        "genus_bodies": sh["genus_bodies"][:100],
        "simplified": simplified,
        "simplify": {"max_error_mm": tol_mm, "per_brick": True, "k_mm": k_mm},
        "tolerance_mm": tol_mm,
        "watertight": check.watertight,
        "winding_consistent": check.winding_consistent,
        "manifold_status": gate["manifold_status"],
        "genus": int(sum(sh["genus_bodies"])),
        "volume": volume_mm,
        "area": area_mm,
        "bbox": [[float(x) for x in vm.min(axis=0)], [float(x) for x in vm.max(axis=0)]],
        "volume_scene": volume_mm / scale ** 3,
        "size_mm": scene.print.size_mm,
        "scale_mm_per_unit": scale,
        "offset_mm": [float(x) for x in offset],
        "cut_plane": None if cut_scene is None else {"z_mm": 0.0, "z_scene": cut_scene},
        "thickness": thickness,
        "thicken": None,
        "hollow": None,
        "bed_contact": contact,
        "dust": dust,
        "peak_rss_mb": rss[-1],
        "bricks": {
            "brick": b, "bricks_per_axis": nbr, "engine": engine.describe, "workers": engine.workers,
            "seed_tasks": parts_n, "brick_tasks": len(brick_s), "rounds": rounds,
            "computed": dict(computed), "cached": tc.hits, "seam_vertices": st.seam_vertices,
            "brick_seconds": brick_s, "peak_rss_mb": {("driver" if k == -1 else str(k)): v for k, v in rss.items()},
        },
    }
    if simplified:
        stats["hausdorff_mm"] = [float(x) * scale for x in haus]
    if auto is not None:
        stats["iterations_auto"] = auto
    if keep_parts:
        stats["_parts"] = [r for _, _, r in results]
    rep.end()
    for w in warnings:
        log.warning(w)
    res = MeshResult(vm, f, col, scale, offset, level, grid.h, stats, warnings, None, None, v32, scene=scene)
    res.thickness = t_all
    return res
