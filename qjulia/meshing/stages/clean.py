"""The clean stage: the raw mesh to scene units, its components and cavities chosen, wound
outward (:func:`repair.clean`); the one-line error of a job that found no surface."""
from __future__ import annotations

import numpy as np

from .. import repair
from ..arrays import bounds
from .job import MeshJob
from .types import RawMesh, Solid, dust_warning

def no_surface(job: MeshJob, *, cap_only: bool) -> repair.MeshError:
    """The one-line error of a job that found no surface (cap_only: only the cap at the
    bounds, the level encloses the whole box)."""
    g = job.grid
    if cap_only:
        return repair.MeshError(f"no surface in bounds: level {job.level:.4g} encloses the whole box "
                                f"(half-size {g.n * g.h / 2:.4g}); only the cap at the bounds was found")
    return repair.MeshError(f"no surface in bounds (half-size {g.n * g.h / 2:.4g}, level {job.level:.4g}): "
                            "the field has one sign everywhere")


def clean(job: MeshJob, raw: RawMesh) -> Solid:
    """To scene units, the components kept (mesh.keep, mesh.min_component_faces), cavities
    filled unless print.keep_voids (:func:`repair.clean`), wound outward. Raises
    repair.MeshError when there is no surface."""
    grid, ms, pr = job.grid, job.scene.mesh, job.scene.print
    vi, fi = raw.vertices, raw.faces
    if fi.shape[0] == 0:
        raise no_surface(job, cap_only=False)
    if np.any((vi < 1.0) | (vi > grid.n - 1.0), axis=1).all():
        raise no_surface(job, cap_only=True)
    job.rep.phase("clean", total=fi.shape[0], unit="face")
    vi *= grid.h
    vi += grid.lo
    c = repair.clean(vi, fi, keep=ms.keep, min_faces=ms.min_component_faces, voids=pr.keep_voids)
    raw.vertices = raw.faces = None
    f = c.faces
    if job.dust:  # pieces are the outer shells (positive volume); cavities inside them are not pieces
        job.warnings.append(dust_warning(c.bodies, c.voids, c.kept, c.genus_bodies, job.level, grid.h))
    volume = c.volume
    if volume < 0:   # marching cubes winds outward; a negative volume means it did not
        f = np.ascontiguousarray(f[:, ::-1])
        volume = -volume
    v = c.vertices
    lo, hi = bounds(v)
    k_mm = pr.size_mm / float((hi - lo).max())   # mm per scene unit, raw scale
    st = raw.stats
    out = Solid(v, f, c.kept, {"bodies": len(c.genus_bodies), "voids": len(c.genus_voids),
                               "genus_bodies": c.genus_bodies}, volume, "the marching-cubes mesh", k_mm,
                c.degenerate_removed, c.kept, c.dropped, c.voids_dropped, int(f.shape[0]),
                {"de_evals": int(st["de_evals"]), "active_blocks": int(st.get("active_blocks", 0)),
                 "dense": bool(st.get("dense", False))})
    out.extra["_subs"] = raw.subs
    job.lap("clean")
    return out
