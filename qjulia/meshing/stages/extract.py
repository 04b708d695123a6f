"""The extract stage: marching cubes per block of the sparse field (or on the dense grid)."""
from __future__ import annotations

import numpy as np

from ..extract import march_blocks, mesh_dense
from .job import MeshJob
from .types import Blocks, Sampled


def march_field(s: Sampled, *, sub_edge: int | None = None, progress=None) -> Blocks:
    """Marching cubes on the sampled field (:func:`qjulia.meshing.extract.march_blocks` per
    block, grid index units; the dense grid in one call); sub_edge (cells, bs / 2): also
    list the active sub-blocks (the thickening needs them; None: not listed). Frees s's
    arrays. progress: march_blocks' callback (blocks) or None."""
    if s.dense is None:   # the blocks of a sparse field (first: the branch a brick task takes)
        sf = s.sparse
        vb, fb, bd = march_blocks(sf.origins, sf.values, active=sf.active, progress=progress)
        subs = None
        if sub_edge:   # the active sub-blocks (edge bs / 2 cells) of the blocks
            k, i, j, l = np.nonzero(sf.active)
            subs = sf.origins[k] // sub_edge + np.stack([i, j, l], axis=1)
        s.sparse = None
        return Blocks(vb, fb, bd, subs, s.stats)
    vi, fi = mesh_dense(s.dense)
    s.dense = None
    return Blocks(vi, fi, None, None, s.stats)


def extract(job: MeshJob, s: Sampled, *, subs: bool = False) -> Blocks:
    """Marching cubes on the sampled field (:func:`march_field`); subs: also list the active
    sub-blocks (the thickening needs them)."""
    if s.dense is not None:
        job.rep.phase("extract", total=1, unit="grid")
        out = march_field(s)
    else:
        ph = job.rep.phase("extract", total=len(s.sparse.origins), unit="block")
        out = march_field(s, sub_edge=job.scene.mesh.block // 2 if subs else None, progress=ph)
    job.lap("extract")
    return out
