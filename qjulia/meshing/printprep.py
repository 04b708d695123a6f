"""Print preparation on millimetre meshes: the flat base cut (and, later, thickness
analysis, local thickening and hollowing).

Meshes are (vertices (V, 3) float64 mm, faces (F, 3) int64), outward winding,
z up with the print bed at z = 0.
"""
from __future__ import annotations

import numpy as np

from .repair import MeshError

__all__ = ["flat_base"]


def flat_base(v, f, cut: float):
    """Cut the solid with the plane z = min z + cut (manifold3d boolean); keep what is above."""
    import manifold3d
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=np.ascontiguousarray(v, np.float32),
                                            tri_verts=np.ascontiguousarray(f, np.uint32)))
    lo = v.min(axis=0)
    hi = v.max(axis=0)
    size = (hi - lo) * 1.2 + 1.0
    box = manifold3d.Manifold.cube(size.tolist(), center=False).translate(
        [float(lo[0] - 0.1 * size[0]), float(lo[1] - 0.1 * size[1]), float(lo[2] + cut)])
    out = m ^ box
    if out.status() != manifold3d.Error.NoError or out.is_empty():
        raise MeshError("flat base: the cut left no valid solid")
    mm = out.to_mesh()
    return np.asarray(mm.vert_properties[:, :3], np.float64), np.asarray(mm.tri_verts, np.int64)
