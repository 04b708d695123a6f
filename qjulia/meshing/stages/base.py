"""The flat base stage (print.flat_base): the base cut in scene units, before the scale."""
from __future__ import annotations

import numpy as np

from .. import printprep, repair
from .job import MeshJob
from .types import Solid


def flat_base(job: MeshJob, s: Solid) -> Solid:
    """print.flat_base: the flat base cut (:func:`cut_flat_base`), in scene units before the
    scale, so the longest side stays print.size_mm; a no-op without it."""
    if not job.scene.print.flat_base:
        return s
    cb = cut_flat_base(s.vertices, s.faces, job.level)
    s.vertices, s.faces, s.components, s.last = cb.vertices, cb.faces, cb.kept, "the flat-based mesh"
    s.cut_scene = float(s.vertices[:, 2].min())
    s.shell = {"bodies": len(cb.genus_bodies), "voids": len(cb.genus_voids), "genus_bodies": cb.genus_bodies}
    job.lap("base")
    return s


def cut_flat_base(v: np.ndarray, f: np.ndarray, level: float):
    """The flat base cut of a closed mesh in scene units (v (V, 3) float64, f (F, 3) int32):
    the plane 2 % of the height above the bottom, at least twice the iso-level
    (:func:`printprep.flat_base`), then cleaned. Returns the repair.Cleaned mesh; the
    export gate (:func:`repair.export_gate`) checks it with the rest of the job."""
    z = v[:, 2]
    cut = max(0.02 * float(z.max() - z.min()), 2.0 * level)
    v, f = printprep.flat_base(v, f, cut)
    return repair.clean(v, f.astype(np.int32), keep="all", min_faces=0)
