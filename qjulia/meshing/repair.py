"""Mesh cleaning, the validity predicate, simplification (pymeshlab), the manifold gate (manifold3d).

Meshes are (vertices (V, 3) float64, faces (F, 3) int32 or int64) with faces
wound counter-clockwise seen from outside (positive signed volume).

Everything here is linear in the mesh size (one sort of integer edge keys is
the only super-linear step) and runs on the arrays: per-face geometry and the
edge keys come from numba kernels (``cache=True``) with numpy twins
(:func:`face_geometry_np`, :func:`edge_keys_np`, :func:`edge_runs_np`) that the
tests hold equal; the components come from scipy's connected components.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

__all__ = ["MeshError", "SimplifyError", "MeshCheck", "Cleaned", "check_mesh", "clean", "remove_degenerate",
           "face_components", "vertex_components", "shells", "keep_components", "orient_outward", "signed_volume", "face_geometry",
           "simplify", "simplify_to_error", "hausdorff", "hausdorff_both", "distances", "point_distances", "surface_samples", "manifold_gate", "compact"]


class MeshError(RuntimeError):
    """The mesh cannot be made valid (one-line message)."""


class SimplifyError(MeshError):
    """pymeshlab failed on a simplification or a distance measurement (one-line message)."""


# ----------------------------------------------------------------------------
# kernels (numba) and their numpy twins

@nb.njit(cache=True)
def _face_geometry_nb(v, f, area2, vol6):  # pragma: no cover - compiled
    for i in range(f.shape[0]):
        a = f[i, 0]
        b = f[i, 1]
        c = f[i, 2]
        ax = v[a, 0]
        ay = v[a, 1]
        az = v[a, 2]
        e1x = v[b, 0] - ax
        e1y = v[b, 1] - ay
        e1z = v[b, 2] - az
        e2x = v[c, 0] - ax
        e2y = v[c, 1] - ay
        e2z = v[c, 2] - az
        cx = e1y * e2z - e1z * e2y
        cy = e1z * e2x - e1x * e2z
        cz = e1x * e2y - e1y * e2x
        area2[i] = math.sqrt(cx * cx + cy * cy + cz * cz)
        vol6[i] = ax * cx + ay * cy + az * cz


def face_geometry_np(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """numpy twin of :func:`face_geometry`."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2 = b - a, c - a
    cr = np.stack([e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1],
                   e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2],
                   e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]], axis=1)
    return np.sqrt((cr * cr).sum(axis=1)), (a * cr).sum(axis=1)


def face_geometry(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per face: (twice the area (F,) float64, six times the signed volume of the tetrahedron
    with the origin (F,) float64), from one cross product c = (b - a) x (c - a):
    |c| and a . c (= a . (b x c)). Sums give the surface area (/2) and the enclosed volume (/6,
    positive for outward winding)."""
    v = np.ascontiguousarray(v, np.float64)
    f = np.ascontiguousarray(f)
    area2 = np.empty(f.shape[0])
    vol6 = np.empty(f.shape[0])
    if f.shape[0]:
        _face_geometry_nb(v, f, area2, vol6)
    return area2, vol6


@nb.njit(cache=True)
def _edge_keys_nb(f, nv, out):  # pragma: no cover - compiled
    nf = f.shape[0]
    for i in range(nf):
        for j in range(3):
            s = np.int64(f[i, j])
            d = np.int64(f[i, (j + 1) % 3])
            if s < d:
                out[3 * i + j] = (s * nv + d) << 1
            else:
                out[3 * i + j] = ((d * nv + s) << 1) | 1


def edge_keys_np(f: np.ndarray, nv: int) -> np.ndarray:
    """numpy twin of the edge-key kernel: (3F,) int64, for the directed edge s -> d of
    corner j of face i at 3i + j: (min * nv + max) * 2 + (s > d)."""
    s = f.astype(np.int64)
    d = np.roll(s, -1, axis=1)
    return ((np.minimum(s, d) * nv + np.maximum(s, d)) * 2 + (s > d)).ravel()


@nb.njit(cache=True)
def _edge_runs_nb(keys):  # pragma: no cover - compiled
    # keys sorted: runs of equal undirected key (key >> 1), equal directed keys adjacent
    n = keys.shape[0]
    edges = 0
    boundary = 0
    nonmanifold = 0
    misoriented = 0
    i = 0
    while i < n:
        u = keys[i] >> 1
        j = i + 1
        while j < n and (keys[j] >> 1) == u:
            if keys[j] == keys[j - 1] and (j - 1 == i or keys[j - 1] != keys[j - 2]):
                misoriented += 1     # a directed edge used more than once
            j += 1
        cnt = j - i
        edges += 1
        if cnt == 1:
            boundary += 1
        elif cnt > 2:
            nonmanifold += 1
        i = j
    return edges, boundary, nonmanifold, misoriented


def edge_runs_np(keys: np.ndarray) -> tuple[int, int, int, int]:
    """numpy twin of the run kernel: (undirected edges, boundary (used once), non-manifold
    (used more than twice), misoriented (directed edges used more than once)) of sorted keys."""
    if keys.size == 0:
        return 0, 0, 0, 0
    und = keys >> 1
    start = np.flatnonzero(np.r_[True, und[1:] != und[:-1]])
    cnt = np.diff(np.r_[start, keys.size])
    dstart = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    dcnt = np.diff(np.r_[dstart, keys.size])
    return int(start.size), int((cnt == 1).sum()), int((cnt > 2).sum()), int((dcnt > 1).sum())


# ----------------------------------------------------------------------------
# the validity predicate

@dataclass(frozen=True)
class MeshCheck:
    """The validity predicate: a closed, consistently wound, positive-volume 2-manifold
    (every directed edge used exactly once, its reverse exactly once, no degenerate face).

    volume and area are in the mesh's units (cubed, squared); genus is the sum over
    components (components - (V - E + F) / 2), meaningful when watertight."""
    faces: int
    vertices: int
    boundary_edges: int        # undirected edges used by one face
    nonmanifold_edges: int     # undirected edges used by more than two faces
    misoriented_edges: int     # directed edges used more than once (same direction twice)
    degenerate_faces: int      # faces with a repeated vertex index or zero area
    volume: float
    area: float = 0.0
    edges: int = 0
    components: int = 0
    genus: int = 0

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

    def scaled(self, s: float) -> "MeshCheck":
        """The predicate of the same mesh with its vertices multiplied by s > 0."""
        return MeshCheck(self.faces, self.vertices, self.boundary_edges, self.nonmanifold_edges,
                         self.misoriented_edges, self.degenerate_faces, self.volume * s ** 3, self.area * s ** 2,
                         self.edges, self.components, self.genus)


def _used_vertices(nv: int, f: np.ndarray) -> int:
    used = np.zeros(nv, bool)
    used[f.ravel()] = True
    return int(used.sum())


def check_mesh(v: np.ndarray, f: np.ndarray, *, geometry: tuple[float, float, int] | None = None,
               components: int | None = None) -> MeshCheck:
    """The validity predicate in linear time: integer keys of the 3F directed edges
    (min * V + max) * 2 + direction, one sort, one pass over the runs.

    geometry: (area, volume, zero-area faces) when already known (from :func:`clean`);
    components: the number of connected components when already known. Neither is
    recomputed then. Counts only the vertices that faces reference.
    """
    f = np.ascontiguousarray(f)
    nf = int(f.shape[0])
    nv = int(v.shape[0])
    rep = int(((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])).sum()) if nf else 0
    if geometry is None:
        area2, vol6 = face_geometry(v, f)
        area, volume, zero = float(area2.sum() / 2.0), float(vol6.sum() / 6.0), int((area2 == 0).sum())
        del area2, vol6
    else:
        area, volume, zero = geometry
    keys = np.empty(3 * nf, np.int64)
    if nf:
        _edge_keys_nb(f, np.int64(max(nv, 1)), keys)
    keys.sort()
    edges, boundary, nonmanifold, misoriented = _edge_runs_nb(keys) if nf else (0, 0, 0, 0)
    del keys
    nused = _used_vertices(nv, f) if nf else 0
    if components is None:
        components = int(face_components(v, f).max(initial=-1) + 1) if nf else 0
    chi = nused - edges + nf
    return MeshCheck(faces=nf, vertices=nused, boundary_edges=int(boundary), nonmanifold_edges=int(nonmanifold),
                     misoriented_edges=int(misoriented), degenerate_faces=max(rep, int(zero)), volume=float(volume),
                     area=float(area), edges=int(edges), components=int(components),
                     genus=int(components - chi // 2))


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Signed volume by the divergence theorem (positive for outward winding)."""
    if f.shape[0] == 0:
        return 0.0
    return float(face_geometry(v, f)[1].sum() / 6.0)


def orient_outward(v, f):
    """Flip every face when the signed volume is negative."""
    if signed_volume(v, f) < 0:
        return f[:, ::-1].copy()
    return f


# ----------------------------------------------------------------------------
# cleaning: degenerate faces, small components

def vertex_components(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Connected-component label (V,) int32 per vertex (faces sharing a vertex are connected;
    an unreferenced vertex is a component of its own)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = v.shape[0]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    g = coo_matrix((np.ones(e.shape[0], np.int8), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def face_components(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Connected-component label (F,) int32 per face (faces sharing a vertex are connected)."""
    return vertex_components(v, f)[f[:, 0]]


def compact(v, f):
    """Remove unreferenced vertices; faces keep their dtype."""
    used = np.zeros(v.shape[0], bool)
    used[f.ravel()] = True
    remap = (np.cumsum(used) - 1).astype(f.dtype)
    return v[used], remap[f]


@dataclass(frozen=True)
class Cleaned:
    """A cleaned mesh and what cleaning measured on the way (so nothing is computed twice).

    area, volume: of the kept faces, in the mesh's units; kept/dropped: components;
    sizes: face counts of the kept components, largest first; bodies/voids: components
    (before the selection) with positive / negative signed volume, i.e. solid pieces and
    cavities inside them (outward winding); voids_dropped: cavities removed (by voids=False
    or the size selection; also counted in dropped); genus_bodies / genus_voids: the genus
    of each kept body / void shell, largest shell (by faces) first, from its Euler
    characteristic V - F/2 (a closed shell has E = 3F/2; meaningful when watertight)."""
    vertices: np.ndarray
    faces: np.ndarray
    degenerate_removed: int
    kept: int
    dropped: int
    sizes: list = field(default_factory=list)
    area: float = 0.0
    volume: float = 0.0
    bodies: int = 0
    voids: int = 0
    voids_dropped: int = 0
    genus_bodies: list = field(default_factory=list)
    genus_voids: list = field(default_factory=list)


def _shell_genera(vlab, f, counts, vol_c, good) -> tuple[list, list]:
    """Genus of each shell good (component ids; vlab vertex labels, counts faces and vol_c
    signed volume per component, f the faces of the good shells), bodies (volume >= 0) and
    voids apart, largest (by faces) first: chi = V - E + F with E = 3F / 2 (closed),
    genus = 1 - chi / 2."""
    nv_c = np.bincount(vlab[np.unique(f.ravel())], minlength=counts.size)
    genus = 1 - (nv_c[good] - counts[good] // 2) // 2
    order = np.argsort(-counts[good], kind="stable")
    g, vv = genus[order], vol_c[good][order]
    return [int(x) for x in g[vv >= 0]], [int(x) for x in g[vv < 0]]


def shells(v: np.ndarray, f: np.ndarray) -> dict:
    """Bodies and voids of a closed outward mesh: {"bodies", "voids": counts of components with
    positive / negative signed volume, "genus_bodies", "genus_voids": the genus of each,
    largest first}."""
    if f.shape[0] == 0:
        return {"bodies": 0, "voids": 0, "genus_bodies": [], "genus_voids": []}
    vlab = vertex_components(v, f)
    lab = vlab[f[:, 0]]
    counts = np.bincount(lab)
    vol_c = np.bincount(lab, weights=face_geometry(v, f)[1], minlength=counts.size)
    gb, gv = _shell_genera(vlab, f, counts, vol_c, np.flatnonzero(counts))
    return {"bodies": len(gb), "voids": len(gv), "genus_bodies": gb, "genus_voids": gv}


def select_components(counts: np.ndarray, vol6: np.ndarray, *, keep: str = "all", min_faces: int = 0,
                      voids: bool = True) -> np.ndarray:
    """The components :func:`clean` keeps, from their face counts (C,) and signed volumes (C,)
    (any positive multiple): sorted int64 indices. keep "largest": the one with the most
    faces; "all": those with >= min_faces faces (the largest if none has); voids=False also
    drops every cavity (negative volume), keeping the largest body if nothing else is left."""
    if keep == "largest":
        good = np.array([int(np.argmax(counts))])
    else:
        good = np.flatnonzero(counts >= min_faces)
        if good.size == 0:
            good = np.array([int(np.argmax(counts))])
    if not voids:
        good = good[vol6[good] >= 0]
        if good.size == 0:   # only cavities were left: keep the largest component after all
            good = np.array([int(np.argmax(np.where(vol6 > 0, counts, -1)))])
    return good


def clean(v: np.ndarray, f: np.ndarray, *, keep: str = "all", min_faces: int = 0, voids: bool = True) -> Cleaned:
    """Drop degenerate faces (repeated vertex or zero area), then keep the largest component,
    or all with >= min_faces faces (the largest if none has); voids=False also drops every
    cavity (negative signed volume: trapped material for resin, an unprintable hollow for
    FDM), whatever its size. Unreferenced vertices go. One geometry pass
    (:func:`face_geometry`) gives the degenerate faces and the area, volume and sign of
    each component (summed with one bincount)."""
    if f.shape[0] == 0:
        return Cleaned(v, f, 0, 0, 0)
    area2, vol6 = face_geometry(v, f)
    bad = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2]) | (area2 == 0)
    n_bad = int(bad.sum())
    if n_bad:
        f, area2, vol6 = f[~bad], area2[~bad], vol6[~bad]
    vlab = vertex_components(v, f)
    lab = vlab[f[:, 0]]
    counts = np.bincount(lab)
    area_c = np.bincount(lab, weights=area2, minlength=counts.size)
    vol_c = np.bincount(lab, weights=vol6, minlength=counts.size)
    good = select_components(counts, vol_c, keep=keep, min_faces=min_faces, voids=voids)
    n_void_drop = int((vol_c < 0).sum()) - int((vol_c[good] < 0).sum())
    if good.size < counts.size:
        is_good = np.zeros(counts.size, bool)
        is_good[good] = True
        f = f[is_good[lab]]
    gb, gv = _shell_genera(vlab, f, counts, vol_c, good)
    v2, f2 = compact(v, f)
    sizes = sorted((int(c) for c in counts[good]), reverse=True)
    return Cleaned(v2, f2, n_bad, int(good.size), int(counts.size - good.size), sizes,
                   float(area_c[good].sum() / 2.0), float(vol_c[good].sum() / 6.0),
                   int((vol_c > 0).sum()), int((vol_c < 0).sum()), n_void_drop, gb, gv)


def remove_degenerate(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Drop faces with a repeated vertex or zero area; returns (v, f, removed)."""
    area2, _ = face_geometry(v, f)
    bad = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2]) | (area2 == 0)
    return v, f[~bad], int(bad.sum())


def keep_components(v, f, *, keep: str = "all", min_faces: int = 0):
    """Keep the largest component, or all with >= min_faces faces.

    Returns (v, f, kept, dropped, sizes_kept) with unreferenced vertices removed
    (degenerate faces are dropped too; see :func:`clean`).
    """
    c = clean(v, f, keep=keep, min_faces=min_faces)
    return c.vertices, c.faces, c.kept, c.dropped, c.sizes


# ----------------------------------------------------------------------------
# simplification (pymeshlab quadric edge collapse) and measured error

def _mesh(v, f):
    import pymeshlab
    return pymeshlab.Mesh(vertex_matrix=np.asarray(v, np.float64), face_matrix=np.asarray(f, np.int32))


def _meshlab(call):
    """Run call() and turn pymeshlab's exception into SimplifyError."""
    from pymeshlab import PyMeshLabException
    try:
        return call()
    except PyMeshLabException as e:
        raise SimplifyError(str(e).strip().splitlines()[0] if str(e).strip() else "pymeshlab failed") from None


def simplify(v, f, target_faces: int, *, protect: np.ndarray | None = None, source: bool = False):
    """Quadric edge collapse to about target_faces faces, topology preserved (pymeshlab).
    protect (F,) bool: faces left as they are (only the others are collapsed; the vertices
    of protected faces keep their places). Returns (vertices (V, 3) float64, faces (F, 3)
    int32), with source=True also (V,) int64: the input vertex each output vertex was."""
    import pymeshlab
    ms = pymeshlab.MeshSet()
    if protect is None:
        ms.add_mesh(_mesh(v, f))
    else:
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(v, np.float64), face_matrix=np.asarray(f, np.int32),
                                   f_scalar_array=(~np.asarray(protect, bool)).astype(np.float64)))
        _meshlab(lambda: ms.compute_selection_by_condition_per_face(condselect="fq > 0.5"))
    if source:   # vertex quality = input index; a collapse keeps one vertex and its quality
        _meshlab(lambda: ms.compute_scalar_by_function_per_vertex(q="vi"))
    _meshlab(lambda: ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target_faces), preservetopology=True, preservenormal=True, optimalplacement=True,
        planarquadric=True, qualitythr=0.3, autoclean=True, selected=protect is not None))
    m = ms.current_mesh()
    if source:
        return m.vertex_matrix(), m.face_matrix().astype(np.int32), m.vertex_scalar_array().astype(np.int64)
    return m.vertex_matrix(), m.face_matrix().astype(np.int32)


def surface_samples(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Deterministic samples of a triangle surface: every vertex, every face's centroid and
    the midpoints of its three edges ((V + 4F, 3) float64)."""
    v = np.asarray(v, np.float64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return np.concatenate([v, (a + b + c) / 3.0, 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)])


def _measured(ms, src: int, dst: int, n: int) -> np.ndarray:
    """pymeshlab's distance from each of the n vertices of mesh src to the surface of mesh
    dst of the MeshSet ms (samplenum >= the vertex count: every vertex is a sample; fewer
    would be a random subset). Adds the sample mesh to ms."""
    import pymeshlab
    r = _meshlab(lambda: ms.get_hausdorff_distance(sampledmesh=src, targetmesh=dst, samplevert=True,
                                                   sampleface=False, samplenum=n, savesample=True,
                                                   maxdist=pymeshlab.PercentageValue(100.0)))
    ms.set_current_mesh(ms.mesh_number() - 1)   # the sample points, quality = distance
    d = np.asarray(ms.current_mesh().vertex_scalar_array(), np.float64)
    if r["n_samples"] != n or d.shape[0] != n:
        raise SimplifyError("pymeshlab measured a different number of distance samples than asked")
    return d


def distances(v_a, f_a, v_b, f_b) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured distances both ways (pymeshlab, the units of the vertices): (d_ab (V_a,): each
    vertex of A to the surface of B, pts (S, 3): :func:`surface_samples` of B, d_ba (S,):
    each of them to the surface of A). Deterministic: every vertex is a sample (pymeshlab's
    random face sampler is not used)."""
    import pymeshlab
    ms = pymeshlab.MeshSet()
    ms.add_mesh(_mesh(v_a, f_a))
    ms.add_mesh(_mesh(v_b, f_b))
    pts = surface_samples(v_b, np.asarray(f_b))
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=pts))
    d_ab = _measured(ms, 0, 1, int(np.shape(v_a)[0]))
    return d_ab, pts, _measured(ms, 2, 0, int(pts.shape[0]))


def point_distances(points: np.ndarray, v, f) -> np.ndarray:
    """Distance (N,) float64 from each of points (N, 3) to the surface (v, f) (pymeshlab, exact
    point-to-triangle, the units of the vertices)."""
    import pymeshlab
    ms = pymeshlab.MeshSet()
    ms.add_mesh(_mesh(v, f))
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=np.asarray(points, np.float64)))
    return _measured(ms, 1, 0, int(np.shape(points)[0]))


def hausdorff_both(v_a, f_a, v_b, f_b) -> tuple[float, float]:
    """Measured one-sided Hausdorff distances (A -> B, B -> A) from :func:`distances`: every
    vertex of A, and every vertex, centroid and edge midpoint of B. With A the dense raw
    mesh (triangles about half a voxel) its vertices sample it densely; B's centroids and
    edge midpoints cover its large triangles."""
    d_ab, _, d_ba = distances(v_a, f_a, v_b, f_b)
    return float(d_ab.max(initial=0.0)), float(d_ba.max(initial=0.0))


def hausdorff(v_a, f_a, v_b, f_b) -> float:
    """One-sided max distance from the vertices of A to the surface of B."""
    return hausdorff_both(v_a, f_a, v_b, f_b)[0]


#: measured error model of the quadric collapse on marching-cubes meshes of these sets:
#: the 99.9th percentile of the raw vertices' distance to the simplified surface, in
#: voxels, at a fraction r of the raw faces, ~= ERROR_K_VOX * (0.5 / r) ** ERROR_P
#: (examples/classic.toml: resolution 192: r 0.7 -> 0.019 vox, 0.5 -> 0.043, 0.3 -> 0.099;
#: 512: 0.5 -> 0.033, 0.25 -> 0.11). The maximum is set by a few outliers and falls
#: slowly with the face count (192: 0.5 -> 0.19 vox, 0.3 -> 0.32; 512: 0.25 -> 1.06; 1024:
#: 0.4 -> 0.73), which is why pass 1 aims the bulk at PASS1_AT of the bound and pass 2
#: protects the outliers instead of re-targeting the whole mesh.
ERROR_K_VOX = 0.04
ERROR_P = 1.7
PASS1_AT = 0.8
#: the default tolerance tries pass 1 only when the model predicts at most MIN_GAIN of the
#: raw faces (a pass costs 15-25 us per raw face here; at the examples' resolutions and the
#: default tolerance the model predicts about half, and the outliers then leave little);
#: pass 1 aims at most MAX_PASS1, pass 2 at most MAX_PASS2 of the raw faces
MIN_GAIN = 0.4
MAX_PASS1 = 0.9
MAX_PASS2 = 0.99
#: pass 2 protects the raw faces within PROTECT_RINGS rings of a sample over PROTECT_AT * bound
#: (0.8 let new outliers appear next to the protected patches; 0.5 protected so much that
#: pymeshlab's collapse, restricted to the rest, kept 89 % of the faces at 0.1 mm on classic)
PROTECT_AT = 0.65
PROTECT_RINGS = 2


def predict_faces(faces: int, max_error_vox: float) -> int:
    """Pass 1's face target: the fraction r of the raw faces at which the error model puts
    the bulk (99.9th percentile) of the distances at PASS1_AT * max_error_vox (voxels)."""
    if max_error_vox <= 0:
        return faces
    r = 0.5 * (ERROR_K_VOX / (PASS1_AT * max_error_vox)) ** (1.0 / ERROR_P)
    return int(min(faces, max(200, faces * r)))


def _protected_faces(v, f, d_raw, pts, d_pts, limit) -> np.ndarray:
    """(F,) bool: raw faces within PROTECT_RINGS rings of a raw vertex farther than limit from
    the simplified surface, or of the raw vertices nearest a simplified-surface sample
    farther than limit from the raw surface."""
    bad = d_raw > limit
    far = pts[d_pts > limit]
    if far.shape[0]:
        from scipy.spatial import cKDTree
        _, nn = cKDTree(v).query(far, k=4)
        bad[np.asarray(nn).ravel()] = True
    for _ in range(PROTECT_RINGS):
        bad[f[bad[f].any(axis=1)].ravel()] = True
    return bad[f].any(axis=1)


def simplify_to_error(v, f, max_error: float, *, voxel: float = 1.0, min_faces: int = 200,
                      skip_above: float = 1.0):
    """Fewest faces within max_error (units of v) of the input, both ways, in at most two
    quadric-collapse passes.

    Pass 1 collapses to the face target the error model predicts (:func:`predict_faces`,
    for max_error / voxel voxels; at most MAX_PASS1 of the faces) and measures the
    distances both ways (:func:`distances`); it is skipped when the model predicts more
    than skip_above of the faces. When some distances exceed the bound, pass 2 collapses
    the raw mesh again, to the smaller of two targets (at most MAX_PASS2 of the faces):
    "protect", pass 1's face count plus the protected faces, leaving the raw faces around
    every sample over PROTECT_AT of the bound as they are (:func:`_protected_faces`; good
    when the outliers are few), or "retarget", a face target predicted from pass 1's
    measured maximum (max error ~ 1 / faces, with a 25 % margin; good when they are many). A candidate is accepted when it has
    fewer faces than the input, both measured one-sided Hausdorff distances are within the
    bound and it passes :func:`check_mesh`. Returns (v, f, info): the accepted mesh, or
    the input itself (info["simplified"] False). info: passes, targets, faces and measured
    (raw -> simplified, simplified -> raw) error of each pass in the units of v, pass2
    ("protect" or "retarget"), protected faces; check: the :class:`MeshCheck` of the
    returned mesh when simplified.
    """
    nf = int(f.shape[0])
    info = {"passes": 0, "targets": [], "faces": [], "hausdorff": [], "simplified": False}
    e_vox = max_error / voxel
    target = max(min_faces, predict_faces(nf, e_vox))
    if target > skip_above * nf or nf <= min_faces:
        info["skipped"] = f"the error model predicts {target} of {nf} faces for {e_vox:.3g} voxels"
        return v, f, info
    target = min(target, int(MAX_PASS1 * nf))
    protect = None
    for p in range(2):
        vs, fs = simplify(v, f, target, protect=protect)
        if signed_volume(vs, fs) < 0:
            fs = np.ascontiguousarray(fs[:, ::-1])
        d_raw, pts, d_pts = distances(v, f, vs, fs)
        ab, ba = float(d_raw.max(initial=0.0)), float(d_pts.max(initial=0.0))
        info["passes"] += 1
        info["targets"].append(int(target))
        info["faces"].append(int(fs.shape[0]))
        info["hausdorff"].append([ab, ba])
        if max(ab, ba) <= max_error and fs.shape[0] < nf:
            chk = check_mesh(vs, fs)
            if chk.ok:
                info["simplified"] = True
                info["check"] = chk
                return vs, fs, info
        if p == 0:   # the smaller of the two targets
            prot = _protected_faces(v, f, d_raw, pts, d_pts, PROTECT_AT * max_error)
            t_protect = int(fs.shape[0]) + int(prot.sum())
            t_retarget = int(fs.shape[0] * max(ab, ba) / max_error * 1.25)
            if t_protect < t_retarget:
                protect, target = prot, t_protect
                info["pass2"], info["protected_faces"] = "protect", int(prot.sum())
            else:
                target = t_retarget
                info["pass2"] = "retarget"
            if target > MAX_PASS2 * nf:
                break
    return v, f, info


# ----------------------------------------------------------------------------
# the manifold gate

def manifold_gate(v, f, *, keep: bool = False) -> dict:
    """Build a manifold3d.Manifold and raise MeshError unless its status is NoError.

    v (V, 3) float32 is used as it is (other dtypes are converted); f (F, 3) int32 or
    uint32 is viewed as uint32 without a copy. Returns {"manifold_status": name}, and
    "manifold": the Manifold itself when keep (for slices, so it is built once); genus,
    volume and area come from :func:`check_mesh`, not from here.
    """
    import manifold3d
    v = np.ascontiguousarray(v, np.float32)
    f = np.ascontiguousarray(f)
    tri = f.view(np.uint32) if f.dtype == np.int32 else np.ascontiguousarray(f, np.uint32)
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v, tri_verts=tri))
    st = m.status()
    if st != manifold3d.Error.NoError:
        raise MeshError(f"manifold3d rejected the mesh: {st.name}")
    return {"manifold_status": st.name, **({"manifold": m} if keep else {})}
