"""Mesh cleaning, validity predicate, simplification (pymeshlab), manifold gate (manifold3d).

Meshes are (vertices (V, 3) float64, faces (F, 3) int64) with faces wound
counter-clockwise seen from outside (positive signed volume).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MeshError", "MeshCheck", "check_mesh", "remove_degenerate", "face_components", "shell_counts",
           "keep_components", "orient_outward", "signed_volume", "simplify", "simplify_to_error",
           "manifold_gate", "compact", "hausdorff"]


class MeshError(RuntimeError):
    """The mesh cannot be made valid (one-line message)."""


@dataclass(frozen=True)
class MeshCheck:
    """The validity predicate: a closed, consistently wound, positive-volume 2-manifold."""
    faces: int
    vertices: int
    boundary_edges: int        # undirected edges used by one face
    nonmanifold_edges: int     # undirected edges used by more than two faces
    misoriented_edges: int     # edges used twice in the same direction
    degenerate_faces: int      # faces with a repeated vertex index or zero area
    volume: float

    @property
    def watertight(self) -> bool:
        return self.faces > 0 and self.boundary_edges == 0 and self.nonmanifold_edges == 0

    @property
    def winding_consistent(self) -> bool:
        return self.misoriented_edges == 0

    @property
    def ok(self) -> bool:
        return (self.watertight and self.winding_consistent and self.degenerate_faces == 0
                and self.volume > 0)


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Signed volume by the divergence theorem (positive for outward winding)."""
    if f.shape[0] == 0:
        return 0.0
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def check_mesh(v: np.ndarray, f: np.ndarray) -> MeshCheck:
    """Every undirected edge used by exactly two faces, once in each direction."""
    f = np.asarray(f, np.int64)
    deg = remove_degenerate(np.asarray(v, np.float64), f)[2]   # repeated vertex index or zero area
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    nv = max(int(v.shape[0]), 1)
    directed = e[:, 0] * nv + e[:, 1]
    und = np.minimum(e[:, 0], e[:, 1]) * nv + np.maximum(e[:, 0], e[:, 1])
    _, ucount = np.unique(und, return_counts=True)
    _, dcount = np.unique(directed, return_counts=True)
    return MeshCheck(faces=int(f.shape[0]), vertices=int(v.shape[0]),
                     boundary_edges=int((ucount == 1).sum()), nonmanifold_edges=int((ucount > 2).sum()),
                     misoriented_edges=int((dcount > 1).sum()), degenerate_faces=deg,
                     volume=signed_volume(v, f))


def remove_degenerate(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Drop faces with a repeated vertex or zero area; returns (v, f, removed)."""
    rep = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    bad = rep | (area2 == 0)
    return v, f[~bad], int(bad.sum())


def face_components(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Connected-component label (F,) int64 per face (faces sharing a vertex are connected)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = v.shape[0]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    g = coo_matrix((np.ones(e.shape[0], np.int8), (e[:, 0], e[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    return lab[f[:, 0]].astype(np.int64)


def shell_counts(v: np.ndarray, f: np.ndarray) -> tuple[int, int]:
    """(bodies, voids) of an outward-wound closed mesh: components with positive signed
    volume are solid bodies, those with negative volume are cavities inside a body."""
    if f.shape[0] == 0:
        return 0, 0
    lab = face_components(v, f)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    vol = np.bincount(lab, weights=np.einsum("ij,ij->i", a, np.cross(b, c)))
    vol = vol[np.unique(lab)]
    return int((vol > 0).sum()), int((vol < 0).sum())


def keep_components(v, f, *, keep: str = "all", min_faces: int = 0):
    """Keep the largest component, or all with >= min_faces faces.

    Returns (v, f, kept, dropped, sizes_kept) with unreferenced vertices removed.
    """
    if f.shape[0] == 0:
        return v, f, 0, 0, []
    lab = face_components(v, f)
    ids, counts = np.unique(lab, return_counts=True)
    if keep == "largest":
        good = ids[[int(np.argmax(counts))]]
    else:
        good = ids[counts >= min_faces]
        if good.size == 0:
            good = ids[[int(np.argmax(counts))]]
    mask = np.isin(lab, good)
    f2 = f[mask]
    v2, f2 = compact(v, f2)
    sizes = sorted((int(c) for i, c in zip(ids, counts) if i in set(good.tolist())), reverse=True)
    return v2, f2, int(good.size), int(ids.size - good.size), sizes


def compact(v, f):
    """Remove unreferenced vertices."""
    used = np.zeros(v.shape[0], bool)
    used[f.ravel()] = True
    remap = np.cumsum(used) - 1
    return v[used], remap[f]


def orient_outward(v, f):
    """Flip every face when the signed volume is negative."""
    if signed_volume(v, f) < 0:
        return f[:, ::-1].copy()
    return f


def _ms(v, f):
    import pymeshlab
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(v, np.float64), face_matrix=np.asarray(f, np.int32)))
    return ms


def simplify(v, f, target_faces: int):
    """Quadric edge collapse to about target_faces faces, topology preserved (pymeshlab)."""
    ms = _ms(v, f)
    ms.meshing_decimation_quadric_edge_collapse(targetfacenum=int(target_faces), preservetopology=True,
                                                preservenormal=True, optimalplacement=True,
                                                planarquadric=True, qualitythr=0.3, autoclean=True)
    m = ms.current_mesh()
    return m.vertex_matrix().astype(np.float64), m.face_matrix().astype(np.int64)


def hausdorff(v_a, f_a, v_b, f_b) -> float:
    """One-sided max distance from vertices of A to surface B (scene units)."""
    import pymeshlab
    ms = _ms(v_a, f_a)
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(v_b, np.float64), face_matrix=np.asarray(f_b, np.int32)))
    r = ms.get_hausdorff_distance(sampledmesh=0, targetmesh=1, samplevert=True, sampleface=False,
                                  samplenum=int(len(v_a)), maxdist=pymeshlab.PercentageValue(100))  # every vertex, no cut-off
    return float(r["max"])


def simplify_to_error(v, f, max_error: float, *, min_faces: int = 200, rounds: int = 6):
    """Fewest faces (binary search on the target) whose vertices stay within max_error
    (scene units, one-sided Hausdorff from the original vertices) of the simplified surface."""
    lo, hi = min_faces, int(f.shape[0])
    best = (v, f)
    for _ in range(rounds):
        mid = int(np.sqrt(lo * hi))
        vs, fs = simplify(v, f, mid)
        if hausdorff(v, f, vs, fs) <= max_error and check_mesh(vs, fs).ok:
            best, hi = (vs, fs), mid
        else:
            lo = mid
        if hi <= lo * 1.1:
            break
    return best


def manifold_gate(v, f) -> dict:
    """Build a manifold3d.Manifold; raise MeshError unless status is NoError.

    Returns genus, volume, area and bounding box as manifold3d reports them.
    """
    import manifold3d
    mesh = manifold3d.Mesh(vert_properties=np.ascontiguousarray(v, np.float32),
                           tri_verts=np.ascontiguousarray(f, np.uint32))
    m = manifold3d.Manifold(mesh)
    st = m.status()
    if st != manifold3d.Error.NoError:
        raise MeshError(f"manifold3d rejected the mesh: {st.name}")
    return {"manifold_status": st.name, "genus": int(m.genus()), "volume": float(m.volume()),
            "area": float(m.surface_area()), "bbox": [list(map(float, b)) for b in
                                                       np.reshape(m.bounding_box(), (2, 3))]}
