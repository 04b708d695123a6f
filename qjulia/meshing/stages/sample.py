"""The sample stage: the field on the grid, sparse (the flood from the seed lines) or dense."""
from __future__ import annotations

from ..sampling import sample_dense, sample_sparse
from .job import MeshJob
from .types import Sampled

def sample(job: MeshJob, *, dense: bool = False) -> Sampled:
    """Sample the field: the dense grid (dense, or a grid under 48 cells, where the seed lines
    alone cost about as much), else the sparse flood from the seed lines."""
    grid, rep = job.grid, job.rep
    ms = job.scene.mesh
    if dense or job.n < 48:
        rep.phase("sample", total=1, unit="grid")
        vals = sample_dense(grid, job.P, job.level)
        out = Sampled(None, vals, {"de_evals": int(grid.dense_samples), "active_blocks": 0, "dense": True})
    else:
        sf = sample_sparse(grid, job.P, job.level, bs=ms.block, step_scale=0.25 if job.dust else 0.5,
                           progress=rep.phase("sample", unit="sub-block"))
        out = Sampled(sf, None, {**sf.stats, "dense": False})
    job.lap("sample")
    return out
