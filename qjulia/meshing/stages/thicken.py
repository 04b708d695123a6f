"""The thicken stage (print.min_thickness_mm): the parts of the solid thinner than the limit,
only those, thickened (:mod:`qjulia.meshing.thickening`), then cleaned again."""
from __future__ import annotations

import numpy as np

from .. import repair
from ..thickening import thicken_limit, thicken_thin
from .job import MeshJob
from .types import Solid


def thicken(job: MeshJob, s: Solid) -> Solid:
    """Thicken the parts thinner than print.min_thickness_mm, only those
    (:func:`qjulia.meshing.thickening.thicken_thin`), then clean again; a no-op when
    print.min_thickness_mm is 0."""
    subs = s.extra.pop("_subs", None)
    pr, ms, grid = job.scene.print, job.scene.mesh, job.grid
    if pr.min_thickness_mm <= 0:
        return s
    job.rep.phase("thicken", total=s.faces.shape[0], unit="face")
    limit = thicken_limit(pr.min_thickness_mm, pr.size_mm, s.k_mm)
    if subs is None:
        ar = np.arange(2 * -(-job.n // ms.block))
        subs = np.stack(np.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3)
    vt, ft, tinfo = thicken_thin(grid, job.P, job.level, ms.block, subs, s.vertices, s.faces, limit)
    del subs
    k_mm = s.k_mm
    if tinfo["core_points"]:
        ct = repair.clean(vt, ft, keep=ms.keep, min_faces=ms.min_component_faces, voids=pr.keep_voids)
        del vt, ft
        tinfo.update(volume_before=s.volume, volume_after=ct.volume, genus_before=int(sum(s.shell["genus_bodies"])),
                     genus_after=int(sum(ct.genus_bodies)))
        tinfo["volume_added"] = (ct.volume - s.volume) / s.volume
        s.vertices, s.faces, s.volume, s.components = ct.vertices, ct.faces, ct.volume, ct.kept
        s.voids_dropped += ct.voids_dropped
        s.shell = {"bodies": len(ct.genus_bodies), "voids": len(ct.genus_voids), "genus_bodies": ct.genus_bodies}
        s.k_mm = k_mm = pr.size_mm / float((s.vertices.max(axis=0) - s.vertices.min(axis=0)).max())
        s.last = "the thickened mesh"
    tinfo = {"limit_mm": pr.min_thickness_mm, "thickened": bool(tinfo["core_points"]),
             **{k: (x * k_mm if k == "radius" else x) for k, x in tinfo.items()}}
    tinfo["radius_mm"] = tinfo.pop("radius")
    s.thicken = tinfo
    job.lap("thicken")
    return s
