"""The scale stage: scene units to millimetres, the longest side print.size_mm, bed at z = 0."""
from __future__ import annotations

import numpy as np

from ..arrays import bounds
from .job import MeshJob
from .types import Printed, Solid


def scale(job: MeshJob, s: Solid) -> Printed:
    """To millimetres (:func:`to_print_mm`): the longest side print.size_mm, bed at z = 0."""
    vm, k, offset = to_print_mm(s.vertices, job.scene.print.size_mm)
    return Printed(vm, s.faces, k, offset, s.components, s.shell, s.last)


def to_print_mm(v: np.ndarray, size_mm: float) -> tuple[np.ndarray, float, np.ndarray]:
    """Scene-unit vertices (V, 3) to millimetres: the longest side size_mm, centred in x and
    y, the lowest point on the bed (z = 0). Returns (vertices mm (V, 3) float64, scale mm per
    scene unit, offset (3,) mm: mm = scene * scale + offset)."""
    lo, hi = bounds(v)
    scale = size_mm / float((hi - lo).max())
    center = 0.5 * (hi + lo)
    offset = np.array([-center[0], -center[1], -lo[2]]) * scale
    vm = v * scale
    vm += offset
    return vm, scale, offset
