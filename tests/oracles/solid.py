"""An independent solidity check for meshes: write the file, read it back with trimesh,
count the directed edges here (not with qjulia's predicate), and measure the volume.

Used by tests that would otherwise only repeat the pipeline's own gate
(``stats["watertight"]`` is what :func:`qjulia.meshing.repair.check_mesh` said).
"""
from __future__ import annotations

import io

import numpy as np


def edge_defects(faces: np.ndarray) -> dict:
    """Counts of edge defects of a triangle list (F, 3), by sorting the directed edges.

    boundary: directed edges whose reverse is missing; repeated: directed edges used
    more than once (a flipped face, a duplicated face, a non-manifold edge).
    """
    f = np.asarray(faces, np.int64)
    d = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    uniq, count = np.unique(d, axis=0, return_counts=True)
    have = {tuple(e) for e in uniq.tolist()}
    missing_reverse = sum((b, a) not in have for a, b in uniq.tolist())
    return {"boundary": int(missing_reverse), "repeated": int((count > 1).sum()),
            "self_loops": int((d[:, 0] == d[:, 1]).sum())}


def read_back(vertices, faces, ext: str = ".stl", colors=None):
    """Encode with qjulia's writer, decode with trimesh (vertices merged by position, as a
    slicer reading an STL does). Returns the trimesh.Trimesh."""
    import trimesh
    from qjulia.meshing.export import encode_mesh
    data = encode_mesh(ext, vertices, faces, colors)
    return trimesh.load(io.BytesIO(data), file_type=ext.lstrip("."), force="mesh")


def assert_closed_solid(vertices, faces, ext: str = ".stl"):
    """The written file holds a closed, consistently wound, positive-volume 2-manifold with
    the same number of faces. Returns the mesh read back."""
    m = read_back(vertices, faces, ext)
    assert len(m.faces) == len(faces), (len(m.faces), len(faces))
    e = edge_defects(np.asarray(m.faces))
    assert e == {"boundary": 0, "repeated": 0, "self_loops": 0}, e
    area2 = np.linalg.norm(np.cross(m.vertices[m.faces[:, 1]] - m.vertices[m.faces[:, 0]],
                                    m.vertices[m.faces[:, 2]] - m.vertices[m.faces[:, 0]]), axis=1)
    assert np.all(area2 > 0), f"{int((area2 == 0).sum())} zero-area faces"
    assert m.volume > 0, m.volume
    return m


def canonical_mesh(res, scene, n):
    """A mesh job's result (qjulia.meshing.pipeline.MeshResult) in a canonical form that two
    jobs on the same grid share exactly when their meshes are the same: (sorted global
    grid-edge keys of the vertices, faces in those keys' order, each face rotated to start at
    its smallest index, sorted; vertices in that order, mm). Asserts one vertex per edge."""
    from qjulia.meshing.extract import edge_keys
    from qjulia.meshing.pipeline import mesh_grid
    g = mesh_grid(scene, n)
    vi = ((res.vertices - res.offset) / res.scale - g.lo) / g.h
    k = edge_keys(vi, n)
    assert np.unique(k).size == k.size          # one vertex per grid edge
    o = np.argsort(k)
    inv = np.empty_like(o)
    inv[o] = np.arange(o.size)
    f = inv[res.faces]
    r = np.argmin(f, axis=1)
    f = np.stack([f[np.arange(len(f)), (r + i) % 3] for i in range(3)], axis=1)
    return k[o], f[np.lexsort(f.T[::-1])], res.vertices[o]
