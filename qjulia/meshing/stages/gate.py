"""The gate stage: the export gate on the float32 vertices that are written."""
from __future__ import annotations

import numpy as np

from .. import repair
from .job import MeshJob
from .types import Printed

def gate(job: MeshJob, p: Printed, manifold: bool | None = None) -> tuple[np.ndarray, repair.MeshCheck, dict]:
    """The export gate (:func:`repair.export_gate`) on the float32 vertices that are written:
    raises repair.MeshError unless the predicate (and with mesh.manifold_gate, or manifold,
    manifold3d) accepts; p.shell measured (:func:`repair.shells`) where no stage kept it.
    Returns (the float32 vertices (V, 3), the check, the gate record)."""
    job.rep.phase("check", total=p.faces.shape[0], unit="face")
    v32 = p.vertices.astype(np.float32)
    p.faces = np.ascontiguousarray(p.faces, np.int32)
    check, g = repair.export_gate(v32, p.faces, components=p.components, what=p.last,
                                  manifold=job.scene.mesh.manifold_gate if manifold is None else bool(manifold))
    if p.shell is None:   # the shells, where no stage kept them (the bricks, simplification): measured here
        p.shell = repair.shells(p.vertices, p.faces)
    job.lap("check")
    return v32, check, g
