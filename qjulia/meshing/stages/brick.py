"""One brick: the surface stages sample .. simplify on the whole grid, in this process (the
in-process job, and a bricked job whose plan is one brick)."""
from __future__ import annotations

from .clean import clean
from .extract import extract
from .job import MeshJob
from .sample import sample
from .simplify import simplify_solid
from .thicken import thicken
from .types import Solid
from .weld import weld


def one_brick(job: MeshJob, *, dense: bool = False) -> Solid:
    """The surface stages of one brick that is the whole grid: sample (dense: the dense
    grid), extract, weld, clean, thicken, simplify. What :func:`qjulia.meshing.pipeline.mesh`
    runs without bricks, and what a bricked job whose plan is one brick runs
    (:class:`qjulia.distributed.meshjob.Bricks`): whatever one process allows (the dense
    grid, thickening with mesh.keep "largest", face targets, the pymeshlab engine,
    mesh.certify_error) as there. Returns the simplified Solid (scene units)."""
    sampled = sample(job, dense=dense)
    blocks = extract(job, sampled, subs=job.scene.print.min_thickness_mm > 0)
    raw = weld(job, blocks)
    s = clean(job, raw)
    s = thicken(job, s)
    return simplify_solid(job, s)
