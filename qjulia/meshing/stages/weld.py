"""The weld stage: one vertex per grid edge."""
from __future__ import annotations

from ..extract import weld_blocks
from .job import MeshJob
from .types import Blocks, RawMesh


def weld(job: MeshJob, b: Blocks) -> RawMesh:
    """One vertex per grid edge (:func:`qjulia.meshing.extract.weld_blocks`); the dense
    mesh's vertices are unique already."""
    if b.boundary is None:
        out = RawMesh(b.verts, b.faces, b.subs, b.stats)
    else:
        vi, fi = weld_blocks(b.verts, b.faces, b.boundary, job.n)
        out = RawMesh(vi, fi, b.subs, b.stats)
    b.verts = b.faces = b.boundary = None
    job.lap("weld")
    return out
