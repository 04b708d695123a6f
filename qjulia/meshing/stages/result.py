"""The result stage: the MeshResult and its stats; the job's warnings logged once."""
from __future__ import annotations

import logging
import resource
import time

import numpy as np

from .. import repair
from ..arrays import bounds
from .export import MeshResult
from .job import MeshJob
from .types import Printed, Solid

#: the job's warnings are logged under the driver's name (qjulia.validate.budget quiets it)
log = logging.getLogger("qjulia.meshing.pipeline")


def result(job: MeshJob, s: Solid, p: Printed, v32: np.ndarray, check: repair.MeshCheck, g: dict,
           reports: tuple) -> MeshResult:
    """The MeshResult and its stats (see :func:`mesh`); the warnings logged once."""
    thickness, contact, t_all, col = reports
    grid, pr, ph = job.grid, job.scene.print, job.phase
    sh, vm = p.shell, p.vertices
    stats = {
        "elapsed_s": time.perf_counter() - job.tic,
        "sample_mesh_s": sum(ph.get(k, 0.0) for k in ("sample", "extract", "weld", "seed", "brick")),
        "phase_s": ph,
        "resolution": job.n,
        "iterations": job.iterations,
        "level": job.level,
        "voxel": grid.h,
        "bounds_half": grid.n * grid.h / 2,
        "de_evals": int(s.sample["de_evals"]),
        "dense_evals": int(grid.dense_samples),
        "eval_fraction": s.sample["de_evals"] / grid.dense_samples,
        "active_blocks": int(s.sample.get("active_blocks", 0)),
        "dense": bool(s.sample.get("dense", False)),
        "faces_raw": int(s.faces_raw),
        "faces": int(p.faces.shape[0]),
        "vertices": int(vm.shape[0]),
        "degenerate_removed": s.degenerate_removed,
        "components_kept": s.components_kept,
        "components_dropped": s.components_dropped,
        "components": check.components,
        "bodies": sh["bodies"],
        "voids": sh["voids"],
        "voids_dropped": s.voids_dropped,
        "genus_bodies": sh["genus_bodies"][:100],
        "simplified": s.simplified,
        "simplify": s.simplify,
        "tolerance_mm": s.tolerance_mm,
        "watertight": check.watertight,
        "winding_consistent": check.winding_consistent,
        "gate": g["gate"],
        "manifold_status": g["manifold_status"],
        "genus": int(sum(sh["genus_bodies"])),
        "volume": check.volume,
        "area": check.area,
        "bbox": [[float(x) for x in b] for b in bounds(vm)],
        "volume_scene": check.volume / p.scale ** 3,
        "size_mm": pr.size_mm,
        "scale_mm_per_unit": p.scale,
        "offset_mm": [float(x) for x in p.offset],
        "cut_plane": None if s.cut_scene is None else {"z_mm": 0.0, "z_scene": s.cut_scene},
        "thickness": thickness,
        "thicken": s.thicken,
        "hollow": p.hollow,
        "bed_contact": contact,
        "dust": job.dust,
        "peak_rss_mb": _peak_rss_mb(),
        **s.extra,
    }
    if s.simplified and s.hausdorff_mm is not None:
        stats["hausdorff_mm"] = [float(x) for x in s.hausdorff_mm]
        stats.setdefault("hausdorff_method", "sampled")   # (the bricked path measures at samples)
        stats.setdefault("hausdorff_sampled_mm", stats["hausdorff_mm"])
    if job.auto is not None:
        stats["iterations_auto"] = job.auto
    job.rep.end()
    for w in job.warnings:   # returned in MeshResult.warnings and logged once (the CLI shows the log)
        log.warning(w)
    raw_v, raw_f = s.raw if s.raw is not None else (None, None)
    res = MeshResult(vm, p.faces, col, p.scale, p.offset, job.level, grid.h, stats, job.warnings, raw_v, raw_f, v32,
                     scene=job.scene)
    res.thickness = t_all
    return res


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
