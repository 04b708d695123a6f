"""The weld stage: one vertex per grid edge."""
from __future__ import annotations

from ..extract import weld_blocks
from .job import MeshJob
from .types import Blocks, RawMesh


def weld_field(b: Blocks, n: int) -> RawMesh:
    """One vertex per grid edge of a grid of n cells per side
    (:func:`qjulia.meshing.extract.weld_blocks`, grid index units); the dense mesh's vertices
    are unique already. Frees b's arrays."""
    if b.boundary is None:
        out = RawMesh(b.verts, b.faces, b.subs, b.stats)
    else:
        vi, fi = weld_blocks(b.verts, b.faces, b.boundary, n)
        out = RawMesh(vi, fi, b.subs, b.stats)
    b.verts = b.faces = b.boundary = None
    return out


def weld(job: MeshJob, b: Blocks) -> RawMesh:
    """One vertex per grid edge (:func:`weld_field`)."""
    out = weld_field(b, job.n)
    job.lap("weld")
    return out
