"""The extract stage: marching cubes per block of the sparse field (or on the dense grid)."""
from __future__ import annotations

import numpy as np

from ..extract import march_blocks, mesh_dense
from .job import MeshJob
from .types import Blocks, Sampled


def extract(job: MeshJob, s: Sampled, *, subs: bool = False) -> Blocks:
    """Marching cubes on the sampled field; subs: also list the active sub-blocks (the
    thickening needs them)."""
    rep = job.rep
    if s.dense is not None:
        rep.phase("extract", total=1, unit="grid")
        vi, fi = mesh_dense(s.dense)
        s.dense = None
        out = Blocks(vi, fi, None, None, s.stats)
    else:
        sf = s.sparse
        vb, fb, bd = march_blocks(sf.origins, sf.values, active=sf.active,
                                  progress=rep.phase("extract", total=len(sf.origins), unit="block"))
        subs_ = None
        if subs:   # the active sub-blocks (edge bs / 2 cells) of the blocks
            k, i, j, l = np.nonzero(sf.active)
            subs_ = sf.origins[k] // (job.scene.mesh.block // 2) + np.stack([i, j, l], axis=1)
        out = Blocks(vb, fb, bd, subs_, s.stats)
        s.sparse = None
    job.lap("extract")
    return out
