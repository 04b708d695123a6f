"""The sample stage: the field on the grid, sparse (the flood from the seed lines, or a
brick's flood from its seeds) or dense."""
from __future__ import annotations

import numpy as np

from ..sampling import Grid, flood_subblocks, sample_dense, sample_sparse
from .job import MeshJob
from .types import Sampled


def sample_field(grid: Grid, P: np.ndarray, level: float, *, bs: int, step_scale: float = 0.5,
                 dense: bool = False, seeds: np.ndarray | None = None, box: tuple | None = None,
                 backend: str = "numba", progress=None) -> Sampled:
    """The field of the packed parameters P (float64) at the iso-level (scene units) on the
    grid, in blocks of bs cells, in one of three modes:

    - dense: the dense grid ((n+1)^3 float32, :func:`qjulia.meshing.sampling.sample_dense`;
      it has no flood, so seeds, box and backend do not apply: seeds or box raise);
    - seeds None (in process): the sparse flood
      (:func:`qjulia.meshing.sampling.sample_sparse`: the seed lines, marched at step_scale of
      the DE, then the flood over the whole grid); box needs seeds (raises without);
    - seeds ((K,) int64 sub-block keys, a brick's): the flood from them restricted to box
      ((lo, hi) (3,) sub-block indices; None: the whole grid,
      :func:`qjulia.meshing.sampling.flood_subblocks`).

    Sampled.outgoing: None without seeds, else the keys outside the box the flood reached.
    backend: the flood's ("numba" or "scalar"); progress: the flood's callback (sub-blocks) or
    None. Raises ValueError for a box without seeds and for dense with seeds or a box."""
    if dense and (seeds is not None or box is not None):
        raise ValueError("sample_field: dense samples the whole grid; seeds and box are a flood's")
    if box is not None and seeds is None:
        raise ValueError("sample_field: a box restricts a brick's flood; it needs the brick's seeds")
    if seeds is not None:   # a brick's flood (first: the branch a brick task takes)
        sf, out = flood_subblocks(grid, P, level, np.asarray(seeds, np.int64), bs=bs, box=box, progress=progress,
                                  backend=backend)
        return Sampled(sf, None, {**sf.stats, "dense": False}, outgoing=out)
    if dense:
        vals = sample_dense(grid, P, level)
        return Sampled(None, vals, {"de_evals": int(grid.dense_samples), "active_blocks": 0, "dense": True})
    sf = sample_sparse(grid, P, level, bs=bs, step_scale=step_scale, progress=progress, backend=backend)
    return Sampled(sf, None, {**sf.stats, "dense": False})


def sample(job: MeshJob, *, dense: bool = False) -> Sampled:
    """Sample the field (:func:`sample_field`): the dense grid (dense, or a grid under 48
    cells, where the seed lines alone cost about as much), else the sparse flood from the
    seed lines."""
    dense = dense or job.n < 48
    ph = job.rep.phase("sample", total=1, unit="grid") if dense else job.rep.phase("sample", unit="sub-block")
    out = sample_field(job.grid, job.P, job.level, bs=job.scene.mesh.block, step_scale=0.25 if job.dust else 0.5,
                       dense=dense, progress=None if dense else ph)
    job.lap("sample")
    return out
