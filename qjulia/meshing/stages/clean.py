"""The clean stage: the raw mesh to scene units (:func:`to_scene`), its components and
cavities chosen, wound outward (:func:`repair.clean`); in a brick (:func:`pieces`) its
components only labelled (a bricked job chooses them at the stitch, over every brick); the
one-line error of a job that found no surface."""
from __future__ import annotations

import numpy as np

from .. import repair
from ..arrays import bounds
from ..sampling import Grid
from .job import MeshJob
from .types import Pieces, RawMesh, Solid, dust_warning


def on_cap(vi: np.ndarray, n: int) -> np.ndarray:
    """(V,) bool: the vertices vi (V, 3) grid index units in the outer cap layer of a grid of
    n cells per side (an index under 1 or over n - 1: the surface the bounds cut)."""
    return np.any((vi < 1.0) | (vi > n - 1.0), axis=1)


def to_scene(raw: RawMesh, grid: Grid) -> RawMesh:
    """The raw mesh's vertices from grid index units to scene units, in place (returns raw)."""
    raw.vertices *= grid.h
    raw.vertices += grid.lo
    return raw


def pieces(raw: RawMesh, grid: Grid) -> Pieces:
    """A brick's clean (raw: the welded mesh, grid index units, on grid): the vertices off the
    grid's cap layer counted (:func:`on_cap`), the mesh to scene units (:func:`to_scene`, in
    place), the degenerate faces dropped (a repeated vertex or zero area, as
    :func:`repair.clean` drops them), the unused vertices too, and the components labelled
    (:func:`repair.face_components`, renumbered 0 .. C-1) with their raw face counts, areas
    and volumes; which to keep is chosen at the stitch over every brick
    (qjulia.distributed.bricks.stitch). Frees raw's arrays."""
    noncap = int((~on_cap(raw.vertices, grid.n)).sum()) if raw.faces.shape[0] else 0
    v, f = to_scene(raw, grid).vertices, raw.faces
    raw.vertices = raw.faces = None
    area2, vol6 = repair.face_geometry(v, f)
    bad = repair.degenerate_mask(f, area2)
    if bad.any():
        f, area2, vol6 = f[~bad], area2[~bad], vol6[~bad]
    used = np.zeros(v.shape[0], bool)
    used[f.ravel()] = True
    remap = (np.cumsum(used) - 1).astype(np.int32)
    source = np.flatnonzero(used)
    v, f = v[used], remap[f]
    if f.shape[0]:
        piece = repair.face_components(v, f).astype(np.int32)
        _, piece = np.unique(piece, return_inverse=True)
        piece = piece.astype(np.int32)
    else:
        piece = np.zeros(0, np.int32)
    npc = int(piece.max(initial=-1)) + 1
    return Pieces(v, f, source, piece, np.bincount(piece, minlength=npc).astype(np.int64),
                  np.bincount(piece, weights=area2, minlength=npc), np.bincount(piece, weights=vol6, minlength=npc),
                  int(bad.sum()), noncap)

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
    if on_cap(vi, grid.n).all():
        raise no_surface(job, cap_only=True)
    job.rep.phase("clean", total=fi.shape[0], unit="face")
    vi = to_scene(raw, grid).vertices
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
