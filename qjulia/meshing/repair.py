"""Mesh cleaning, the validity predicate and the export gate (manifold3d opt-in),
error-bounded simplification (qjulia's quadric collapse or pymeshlab's).

Meshes are (vertices (V, 3) float64, faces (F, 3) int32 or int64) with faces
wound counter-clockwise seen from outside (positive signed volume).

Everything here is linear in the mesh size (the only sorts are of the few edges at
each vertex) and runs on the arrays: per-face geometry, the edge counts and the
components come from numba kernels (``cache=True``) with numpy twins
(:func:`face_geometry_np`, :func:`edge_runs_np` of sorted :func:`edge_keys_np`,
:func:`vertex_components_np`, scipy's connected components) that the tests hold equal.
The kernels see int32 faces only (int64 ones are cast at the Python boundary, V < 2**31):
one compiled signature each, whatever the caller's dtype.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from ..scene import SIMPLIFIERS
from .distance import (TriangleGrid, _face_cross, collapse_distances, distance_to_surface, sample_sources,
                       surface_samples)

__all__ = ["MeshError", "SimplifyError", "MeshCheck", "Cleaned", "check_mesh", "export_gate", "clean",
           "face_components", "vertex_components", "shells", "signed_volume", "face_geometry",
           "simplify", "simplify_faces", "simplify_to_error", "SIMPLIFIERS", "hausdorff", "hausdorff_both", "distances",
           "point_distances", "surface_samples", "build_manifold", "manifold_gate", "compact", "select_components",
           "winding_numbers", "cavities_in"]


def _simplifier():
    """(simplify_qem, SimplifySettings) of :mod:`qjulia.meshing.simplify`, imported on first use
    (a job that does not simplify never loads the simplifier); a name already set on this module
    (a test's stand-in) is the one used."""
    g = globals()
    if "simplify_qem" not in g or "SimplifySettings" not in g:
        from . import simplify
        g.setdefault("simplify_qem", simplify.simplify_qem)
        g.setdefault("SimplifySettings", simplify.SimplifySettings)
    return g["simplify_qem"], g["SimplifySettings"]


def __getattr__(name):   # repair.simplify_qem / repair.SimplifySettings: the simplifier's, on first use
    if name in ("simplify_qem", "SimplifySettings"):
        return _simplifier()[name == "SimplifySettings"]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _beside(main, fn, *args):
    """main() here while fn(*args) runs on a thread of its own, where numba has more than one
    (fn: a nogil kernel on arrays made by the caller: the thread allocates nothing, so the
    memory it leaves is in no other allocator arena than the caller's); returns main()'s result.
    Returns or raises only once fn has ended (fn never writes on after it), even when main
    raises or a Ctrl-C comes while waiting (its KeyboardInterrupt is raised after); fn's
    exception is raised when main returned. One thread: fn runs here, then main."""
    from ..fractal.packets import get_num_threads
    if get_num_threads() <= 1:
        fn(*args)
        return main()
    import threading
    errors: list = []
    done = threading.Event()   # (not Thread.join: Python 3.11's, interrupted, marks a running thread stopped)

    def run():
        try:
            fn(*args)
        except BaseException as e:   # raised below, in the calling thread
            errors.append(e)
        finally:
            done.set()
    threading.Thread(target=run, name="qjulia-beside", daemon=True).start()
    try:
        r = main()
    finally:
        interrupted = None
        while not done.is_set():
            try:
                done.wait()
            except BaseException as e:   # a signal handler's: raised once fn has ended
                interrupted = interrupted or e
        if interrupted is not None:
            raise interrupted
    if errors:
        raise errors[0]
    return r


class MeshError(RuntimeError):
    """The mesh cannot be made valid (one-line message)."""


class SimplifyError(MeshError):
    """pymeshlab failed on a simplification or a distance measurement (one-line message)."""


# ----------------------------------------------------------------------------
# kernels (numba) and their numpy twins

@nb.njit(cache=True, error_model="numpy", nogil=True)
def _face_geometry_nb(v, f, area2, vol6):  # pragma: no cover - compiled
    for i in range(f.shape[0]):
        a = f[i, 0]
        ax = v[a, 0]
        ay = v[a, 1]
        az = v[a, 2]
        cx, cy, cz = _face_cross(v, f, i)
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
    f = np.ascontiguousarray(f, np.int32)   # (int64 faces, from print prep, compiled a second signature)
    area2 = np.empty(f.shape[0])
    vol6 = np.empty(f.shape[0])
    if f.shape[0]:
        _face_geometry_nb(v, f, area2, vol6)
    return area2, vol6


def edge_keys_np(f: np.ndarray, nv: int) -> np.ndarray:
    """The integer keys of the directed edges, (3F,) int64: for the directed edge s -> d of
    corner j of face i at 3i + j, (min * nv + max) * 2 + (s >= d) (the numpy twin of
    :func:`_edge_buckets_nb` is edge_runs_np of these keys, sorted)."""
    s = f.astype(np.int64)
    d = np.roll(s, -1, axis=1)
    return ((np.minimum(s, d) * nv + np.maximum(s, d)) * 2 + (s >= d)).ravel()


@nb.njit(cache=True, error_model="numpy", nogil=True)
def _edge_buckets_nb(f, nv):  # pragma: no cover - compiled
    """The edge counts of :func:`edge_runs_np` without a global sort: the 3F directed
    edges bucketed by their smaller end (a counting sort, O(V + F)), each bucket's
    (larger end * 2 + direction) values sorted in place (a few per vertex), then the same
    runs. Returns (undirected edges, boundary, non-manifold, misoriented)."""
    nf = f.shape[0]
    start = np.zeros(nv + 1, np.int64)
    for i in range(nf):
        for j in range(3):
            s = f[i, j]
            d = f[i, (j + 1) % 3]
            start[min(s, d) + 1] += 1
    for i in range(nv):
        start[i + 1] += start[i]
    fill = np.empty(nv, np.int64)   # a loop, not a slice copy (one more compiled function)
    for i in range(nv):
        fill[i] = start[i]
    val = np.empty(3 * nf, np.int64)
    for i in range(nf):
        for j in range(3):
            s = np.int64(f[i, j])
            d = np.int64(f[i, (j + 1) % 3])
            if s < d:
                lo, x = s, d << 1
            else:
                lo, x = d, (s << 1) | 1
            val[fill[lo]] = x
            fill[lo] += 1
    edges = 0
    boundary = 0
    nonmanifold = 0
    misoriented = 0
    for v in range(nv):
        a = start[v]
        b = start[v + 1]
        for k in range(a + 1, b):   # insertion sort of the bucket
            x = val[k]
            m = k - 1
            while m >= a and val[m] > x:
                val[m + 1] = val[m]
                m -= 1
            val[m + 1] = x
        i = a
        while i < b:
            u = val[i] >> 1
            j = i + 1
            while j < b and (val[j] >> 1) == u:
                if val[j] == val[j - 1] and (j - 1 == i or val[j - 1] != val[j - 2]):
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
    """(undirected edges, boundary (used once), non-manifold (used more than twice),
    misoriented (directed edges used more than once)) of sorted edge keys."""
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
    nonfinite_vertices: int = 0   # vertices with a NaN or infinite coordinate
    bad_indices: int = 0          # face indices outside [0, V)

    @property
    def watertight(self) -> bool:
        return (self.faces > 0 and self.boundary_edges == 0 and self.nonmanifold_edges == 0
                and self.bad_indices == 0)

    @property
    def winding_consistent(self) -> bool:
        return self.misoriented_edges == 0

    @property
    def ok(self) -> bool:
        return (self.watertight and self.winding_consistent and self.degenerate_faces == 0
                and self.volume > 0 and self.nonfinite_vertices == 0 and self.bad_indices == 0)

    def scaled(self, s: float) -> "MeshCheck":
        """The predicate of the same mesh with its vertices multiplied by s > 0."""
        return MeshCheck(self.faces, self.vertices, self.boundary_edges, self.nonmanifold_edges,
                         self.misoriented_edges, self.degenerate_faces, self.volume * s ** 3, self.area * s ** 2,
                         self.edges, self.components, self.genus, self.nonfinite_vertices, self.bad_indices)


def check_mesh(v: np.ndarray, f: np.ndarray, *, geometry: tuple[float, float, int] | None = None,
               components: int | None = None) -> MeshCheck:
    """The validity predicate in linear time: every vertex coordinate finite, every face
    index in [0, V), then the 3F directed edges bucketed by their smaller end (a counting
    sort) and counted run by run (:func:`_edge_buckets_nb`).

    geometry: (area, volume, zero-area faces) when already known (from :func:`clean`);
    components: the number of connected components when already known. Neither is
    recomputed then. Counts only the vertices that faces reference. A mesh with an index
    out of range is reported with bad_indices and nothing else computed from its faces.
    """
    f = np.ascontiguousarray(f)
    nf = int(f.shape[0])
    nv = int(v.shape[0])
    nonfinite = 0 if np.isfinite(v).all() else int(nv - np.isfinite(v).all(axis=1).sum())
    bad = 0
    if nf and (f.min() < 0 or f.max() >= nv):
        bad = int(((f < 0) | (f >= nv)).any(axis=1).sum())
    if bad:
        return MeshCheck(faces=nf, vertices=0, boundary_edges=0, nonmanifold_edges=0, misoriented_edges=0,
                         degenerate_faces=0, volume=float("nan"), nonfinite_vertices=nonfinite, bad_indices=bad)
    if nf:   # the used vertices (a nogil kernel into a mask made here) beside the edge counts (here)
        fi, mask = np.ascontiguousarray(f, np.int32), np.zeros(nv, np.bool_)
        edges, boundary, nonmanifold, misoriented = _beside(lambda: _edge_buckets_nb(fi, nv), _used_mask_nb, fi, mask)
        nused = int(mask.sum())
        del fi, mask
    else:
        edges = boundary = nonmanifold = misoriented = nused = 0
    # the rest after the edge counts, not beside them: their arrays and these at once would
    # raise the job's peak memory (the face geometry's by a half of the counts')
    rep = int(((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])).sum()) if nf else 0
    if geometry is None:
        area2, vol6 = face_geometry(v, f)
        with np.errstate(invalid="ignore", over="ignore"):   # non-finite vertices: counted above
            area, volume, zero = float(area2.sum() / 2.0), float(vol6.sum() / 6.0), int((area2 == 0).sum())
        del area2, vol6
    else:
        area, volume, zero = geometry
    if components is None:
        components = int(face_components(v, f).max(initial=-1) + 1) if nf else 0
    chi = nused - edges + nf
    return MeshCheck(faces=nf, vertices=nused, boundary_edges=int(boundary), nonmanifold_edges=int(nonmanifold),
                     misoriented_edges=int(misoriented), degenerate_faces=max(rep, int(zero)), volume=float(volume),
                     area=float(area), edges=int(edges), components=int(components),
                     genus=int(components - chi // 2), nonfinite_vertices=nonfinite, bad_indices=0)


def export_gate(v32: np.ndarray, f: np.ndarray, *, components: int | None = None,
                manifold: bool = False, what: str = "the mesh") -> tuple[MeshCheck, dict]:
    """The gate before export, on exactly what is written (v32 (V, 3) float32, f (F, 3)
    int32): :func:`check_mesh` must say ok (MeshError naming the defects and what, the
    step that made the mesh, otherwise), and with manifold also manifold3d
    (:func:`manifold_gate`, built from the arrays without copies). Returns (the check, in
    the units of v32; {"gate": "check_mesh" or "check_mesh+manifold3d", "manifold_status":
    the manifold3d status name or None when it did not run}). components: the known
    component count (topology only; not recomputed)."""
    chk = check_mesh(v32, f, components=components)
    if not chk.ok:
        raise MeshError(f"{what} is not a valid closed solid: {chk}")
    out = {"gate": "check_mesh", "manifold_status": None}
    if manifold:
        out.update(manifold_gate(v32, f))
        out["gate"] = "check_mesh+manifold3d"
    return chk, out


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Signed volume by the divergence theorem (positive for outward winding)."""
    if f.shape[0] == 0:
        return 0.0
    return float(face_geometry(v, f)[1].sum() / 6.0)


# ----------------------------------------------------------------------------
# cleaning: degenerate faces, small components

@nb.njit(cache=True, error_model="numpy", nogil=True)
def _vertex_labels_nb(f, nv):  # pragma: no cover - compiled
    """Union-find over the vertices (faces join their corners; the smaller index is the
    root): (V,) int32 component labels numbered by the smallest vertex of each component,
    an unreferenced vertex a component of its own (as scipy's connected components)."""
    parent = np.empty(nv, np.int64)   # a loop, not np.arange (one more compiled function)
    for i in range(nv):
        parent[i] = i
    for i in range(f.shape[0]):
        for j in range(2):
            a = f[i, j]
            b = f[i, j + 1]
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            while parent[b] != b:
                parent[b] = parent[parent[b]]
                b = parent[b]
            if a < b:
                parent[b] = a
            elif b < a:
                parent[a] = b
    lab = np.empty(nv, np.int32)
    k = 0
    for i in range(nv):
        if parent[i] == i:
            lab[i] = k
            k += 1
        else:
            lab[i] = lab[parent[i]]   # parent[i] < i: already labelled
    return lab


def vertex_components(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Connected-component label (V,) int32 per vertex (faces sharing a vertex are connected;
    an unreferenced vertex is a component of its own), components numbered by their
    smallest vertex index (:func:`_vertex_labels_nb`)."""
    return _vertex_labels_nb(np.ascontiguousarray(f, np.int32), int(v.shape[0]))


def face_components(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Connected-component label (F,) int32 per face (faces sharing a vertex are connected),
    numbered as :func:`vertex_components`."""
    return vertex_components(v, f)[f[:, 0]] if f.shape[0] else np.zeros(0, np.int32)


def vertex_components_np(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The scipy twin of :func:`vertex_components` (scipy's connected components)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    n = v.shape[0]
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
    g = coo_matrix((np.ones(e.shape[0], np.int8), (e[:, 0], e[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1].astype(np.int32)


def face_components_np(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The scipy twin of :func:`face_components`."""
    return vertex_components_np(v, f)[f[:, 0]]


def _used_mask(nv: int, f: np.ndarray) -> np.ndarray:
    """(V,) bool: the vertices that faces f ((F, 3) ints in [0, V)) reference (the numpy twin
    of :func:`_used_mask_nb`)."""
    used = np.zeros(nv, bool)
    used[f.ravel()] = True
    return used


@nb.njit(cache=True, nogil=True)
def _used_mask_nb(f, used):  # pragma: no cover - compiled
    """used[i] = True for every vertex i that faces f ((F, 3) int32 in [0, V)) reference; used:
    (V,) bool made (zeroed) by the caller, so a thread running this allocates nothing."""
    for i in range(f.shape[0]):
        for j in range(3):
            used[f[i, j]] = True


def degenerate_mask(f: np.ndarray, area2: np.ndarray) -> np.ndarray:
    """(F,) bool: the faces f (F, 3) that :func:`clean` drops as degenerate: a repeated
    vertex or zero area (area2 (F,): twice each face's area, :func:`face_geometry`)."""
    return (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2]) | (area2 == 0)


def compact(v, f, *, used: np.ndarray | None = None):
    """Remove unreferenced vertices; faces keep their dtype. used: the (V,) bool mask of the
    referenced vertices when already known (:func:`_used_mask` of f)."""
    if used is None:
        used = _used_mask(v.shape[0], f)
    remap = (np.cumsum(used) - 1).astype(f.dtype)
    return np.take(v, np.flatnonzero(used), axis=0), remap[f]   # (np.take: a quarter of v[used]'s time)


@dataclass(frozen=True)
class Cleaned:
    """A cleaned mesh and what cleaning measured on the way (so nothing is computed twice).

    area, volume: of the kept faces, in the mesh's units; kept/dropped: components;
    sizes: face counts of the kept components, largest first; bodies/voids: components
    (before the selection) with positive / negative signed volume, i.e. solid pieces and
    cavities inside them (outward winding); voids_dropped: cavities of the kept bodies filled
    by voids=False (also counted in dropped; a cavity inside a dropped body goes with it
    and is counted in dropped only); genus_bodies / genus_voids: the genus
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


def _shell_genera(vlab, f, counts, vol_c, good, used: np.ndarray | None = None) -> tuple[list, list]:
    """Genus of each shell good (component ids; vlab vertex labels, counts faces and vol_c
    signed volume per component, f the faces of the good shells; used: their vertices' mask
    (:func:`_used_mask` of f) when already known), bodies (volume >= 0) and voids apart,
    largest (by faces) first: chi = V - E + F with E = 3F / 2 (closed), genus = 1 - chi / 2."""
    if used is None:
        used = _used_mask(vlab.size, f)       # (a mask, not np.unique: no sort of 3F indices)
    nv_c = np.bincount(vlab[used], minlength=counts.size)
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


def winding_numbers(points: np.ndarray, v: np.ndarray, f: np.ndarray, *, chunk: int = 1 << 19) -> np.ndarray:
    """Generalised winding numbers (K,) float64 of the closed mesh (v (V, 3), f (F, 3)) at
    points (K, 3): the faces' signed solid angles seen from each point (Van Oosterom and
    Strackee's formula) over 4 pi; about 1 inside an outward shell, 0 outside, -1 inside a
    cavity shell (0 without work for a point outside the faces' bounding box). Work K * F,
    in chunks of about chunk point-face pairs."""
    pts = np.asarray(points, np.float64)
    out = np.zeros(pts.shape[0])
    if out.size == 0 or f.shape[0] == 0:
        return out
    v = np.asarray(v, np.float64)
    used = v[np.unique(f)]
    inbox = np.all((pts >= used.min(axis=0)) & (pts <= used.max(axis=0)), axis=1)
    p = pts[inbox]
    if p.shape[0] == 0:
        return out
    acc = np.zeros(p.shape[0])
    step = max(1, chunk // p.shape[0])
    for s in range(0, f.shape[0], step):
        tri = v[f[s:s + step]]                                   # (m, 3, 3)
        r = tri[None, :, :, :] - p[:, None, None, :]             # (K, m, 3, 3)
        a, b, c = r[:, :, 0], r[:, :, 1], r[:, :, 2]
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        num = np.einsum("kmi,kmi->km", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("kmi,kmi->km", a, b) * lc + np.einsum("kmi,kmi->km", b, c) * la
               + np.einsum("kmi,kmi->km", c, a) * lb)
        acc += np.arctan2(num, den).sum(axis=1)
    out[inbox] = acc / (2.0 * np.pi)
    return out


def select_components(counts: np.ndarray, vol6: np.ndarray, *, keep: str = "all", min_faces: int = 0,
                      voids: bool = True, enclosed=None) -> tuple[np.ndarray, int]:
    """The components :func:`clean` keeps, from their face counts (C,) and signed volumes (C,)
    (any positive multiple): (sorted int64 indices, cavities filled).

    Bodies (volume >= 0) are selected by size: keep "largest": the one with the most faces;
    "all": those with >= min_faces faces (the largest if none has). A cavity (negative
    volume) is a boundary of the body around it, not a piece of its own, so the size rule
    does not apply to it: it goes with that body. enclosed(cavity ids, dropped body ids)
    -> (K,) bool says which cavities lie inside a dropped body (those are dropped with it;
    None: when bodies are dropped, every cavity counts as inside a kept one). voids=False
    drops every other cavity too, and counts it as filled. Without any body (an inward
    wound mesh) the size rule applies to every component and nothing counts as filled."""
    comp = np.arange(counts.size)
    body = vol6 >= 0
    if not body.any():
        if keep == "largest":
            return np.array([int(np.argmax(counts))]), 0
        good = np.flatnonzero(counts >= min_faces)
        return (good if good.size else np.array([int(np.argmax(counts))])), 0
    if keep == "largest":
        kb = np.array([int(np.argmax(np.where(body, counts, -1)))])
    else:
        kb = comp[body & (counts >= min_faces)]
        if kb.size == 0:
            kb = np.array([int(np.argmax(np.where(body, counts, -1)))])
    cav = comp[~body]
    dropped = np.setdiff1d(comp[body], kb)
    if cav.size and dropped.size and enclosed is not None:
        cav = cav[~np.asarray(enclosed(cav, dropped), bool)]
    if voids:
        return np.union1d(kb, cav).astype(np.int64), 0
    return kb.astype(np.int64), int(cav.size)


def cavities_in(v: np.ndarray, f: np.ndarray, lab: np.ndarray):
    """The enclosed callback of :func:`select_components` for a closed outward mesh (v, f)
    with face component labels lab (F,): a cavity is inside a dropped body when the winding
    number of its first vertex (:func:`winding_numbers`) is over 1/2 for the dropped
    bodies' faces, or (the same answer, tested on whichever set of faces is smaller) under
    1/2 for the kept bodies'."""
    def enclosed(cav: np.ndarray, dropped: np.ndarray) -> np.ndarray:
        first = np.full(int(lab.max()) + 1, f.shape[0])
        np.minimum.at(first, lab, np.arange(f.shape[0]))  # each component's first face
        pts = v[f[first[cav], 0]]
        in_dropped = np.isin(lab, dropped)
        in_body = np.isin(lab, cav, invert=True)
        kept = in_body & ~in_dropped
        if in_dropped.sum() <= kept.sum():
            return winding_numbers(pts, v, f[in_dropped]) > 0.5
        return winding_numbers(pts, v, f[kept]) <= 0.5
    return enclosed


def clean(v: np.ndarray, f: np.ndarray, *, keep: str = "all", min_faces: int = 0, voids: bool = True) -> Cleaned:
    """Drop degenerate faces (repeated vertex or zero area), then keep the largest component,
    or all with >= min_faces faces (the largest if none has); a cavity (negative signed
    volume) stays with the body around it whatever its size (:func:`select_components`),
    and voids=False fills every cavity of a kept body (trapped material for resin, an
    unprintable hollow for FDM). Unreferenced vertices go. One geometry pass
    (:func:`face_geometry`) gives the degenerate faces and the area, volume and sign of
    each component (summed with one bincount)."""
    if f.shape[0] == 0:
        return Cleaned(v, f, 0, 0, 0)
    # the face geometry (a nogil kernel into arrays made here) beside the components (here)
    vg, fg = np.ascontiguousarray(v, np.float64), np.ascontiguousarray(f, np.int32)
    area2, vol6 = np.empty(f.shape[0]), np.empty(f.shape[0])
    vlab = _beside(lambda: vertex_components(v, fg), _face_geometry_nb, vg, fg, area2, vol6)
    del vg, fg
    bad = degenerate_mask(f, area2)   # (after: its temporaries not beside the labels)
    n_bad = int(bad.sum())
    if n_bad:   # the components of the faces kept (rare: marching cubes' samples are nudged off the level)
        ok = np.flatnonzero(~bad)
        f, area2, vol6 = np.take(f, ok, axis=0), area2[ok], vol6[ok]
        vlab = vertex_components(v, f)
    lab = vlab[f[:, 0]]
    counts = np.bincount(lab)
    area_c = np.bincount(lab, weights=area2, minlength=counts.size)
    vol_c = np.bincount(lab, weights=vol6, minlength=counts.size)
    good, n_void_drop = select_components(counts, vol_c, keep=keep, min_faces=min_faces, voids=voids,
                                          enclosed=cavities_in(v, f, lab))
    if good.size < counts.size:
        is_good = np.zeros(counts.size, bool)
        is_good[good] = True
        f = np.take(f, np.flatnonzero(is_good[lab]), axis=0)   # (a quarter of f[mask]'s time)
    used = _used_mask(v.shape[0], f)
    gb, gv = _shell_genera(vlab, f, counts, vol_c, good, used)
    v2, f2 = compact(v, f, used=used)
    sizes = sorted((int(c) for c in counts[good]), reverse=True)
    return Cleaned(v2, f2, n_bad, int(good.size), int(counts.size - good.size), sizes,
                   float(area_c[good].sum() / 2.0), float(vol_c[good].sum() / 6.0),
                   int((vol_c > 0).sum()), int((vol_c < 0).sum()), n_void_drop, gb, gv)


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
    """Distance (N,) float64 from each of points (N, 3) to the surface (v, f), exact
    point-to-triangle, in the units of the vertices (:func:`distance.distance_to_surface`)."""
    return distance_to_surface(np.asarray(points, np.float64), v, f)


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


# SIMPLIFIERS (from qjulia.scene): "qem", the quadric collapse of
# :mod:`qjulia.meshing.simplify` (the default), and "pymeshlab", its quadric edge
# collapse (the reference, for comparison)
#: "qem" caps every collapse's quadric cost at (QEM_COST_AT * bound)^2 and keeps the raw
#: positions of the two ends of every collapse within QEM_NEAR_AT * bound of the new fan
#: (examples/classic.toml at 80 mm, resolution 512, 1.99 M raw faces: the measured
#: Hausdorff both ways is 0.75 / 0.87 of the bound at 0.025, 0.05 and 0.1 mm, with no
#: sample over it; without the near guard a few raw vertices on thin ridges end up at up
#: to 3.7 x the bound)
QEM_COST_AT = 1.25
QEM_NEAR_AT = 0.7
#: pass 2 of "qem" also scales the cost cap by PASS2_COST * bound / pass 1's maximum
PASS2_COST = 0.9


def simplify_faces(v, f, target_faces: int, *, engine: str = "qem"):
    """Collapse to about target_faces faces (no error bound) with the chosen engine (see
    SIMPLIFIERS); returns (vertices (V, 3) float64, faces (F, 3) int32, outward)."""
    if engine not in SIMPLIFIERS:
        raise ValueError(f"simplifier: expected one of {', '.join(SIMPLIFIERS)}, got {engine!r}")
    if engine == "pymeshlab":
        vs, fs = simplify(v, f, target_faces)
        if signed_volume(vs, fs) < 0:
            fs = np.ascontiguousarray(fs[:, ::-1])
        return vs, fs
    simplify_qem, settings = _simplifier()
    vs, fs, _ = simplify_qem(v, f, settings(target_faces=int(target_faces)))
    return vs, fs


def _measure(v, f, vs, fs, grid_raw: TriangleGrid, vertex_map=None, exact_above: float = 0.0):
    """(d_raw (V,): raw vertices to the simplified surface, pts (S, 3): surface_samples of the
    simplified mesh (each edge midpoint once: it is closed), d_pts (S,): each to the raw
    surface), units of v; d_pts exact. d_raw exact too without vertex_map; with it (the
    collapse's, (V,)) exact wherever over exact_above and an upper bound no larger than
    exact_above elsewhere (:func:`qjulia.meshing.distance.collapse_distances`), so its
    maximum is exact once over exact_above, never under the exact one, and every
    d_raw > exact_above is decided exactly."""
    if vertex_map is None:
        d_raw = TriangleGrid(vs, fs).distances(v)
    else:
        d_raw = collapse_distances(v, f, vs, fs, vertex_map, exact_above)
    pts = surface_samples(vs, fs, closed=True)
    return d_raw, pts, grid_raw.distances(pts)


def _locked_after(f, nv, d_raw, d_pts, nvs, fs, vmap, limit, bound=None, max_error=np.inf) -> np.ndarray:
    """(V,) bool: the raw vertices pass 2 locks: every raw vertex farther than limit from the
    simplified surface, every raw vertex collapsed into a simplified vertex whose sample (a
    vertex, a face centroid, an edge midpoint of :func:`_measure`) is farther than limit
    from the raw surface, every raw vertex collapsed into the same survivor as one of
    those, and PROTECT_RINGS rings of raw faces around them. bound: the pass's
    :class:`qjulia.meshing.bound.Bounds` when it was computed (the samples were within
    max_error): also the corners of the raw faces, and the raw vertices collapsed into the
    corners of the simplified faces, whose bound is over max_error."""
    bad = d_raw > limit
    hit = np.zeros(nvs, bool)
    hit[sample_sources(nvs, fs, np.flatnonzero(d_pts > limit), closed=True).ravel()] = True
    if bound is not None:
        bad[f[bound.raw_faces + bound.slack > max_error].ravel()] = True
        hit[fs[bound.simp_faces + bound.slack > max_error].ravel()] = True
    hit[vmap[bad]] = True
    bad |= hit[vmap]
    for _ in range(PROTECT_RINGS):
        bad[f[bad[f].any(axis=1)].ravel()] = True
    return bad


def _record(info, target, fs, d_raw, d_pts):
    ab, ba = float(d_raw.max(initial=0.0)), float(d_pts.max(initial=0.0))
    info["passes"] += 1
    info["targets"].append(int(target))
    info["faces"].append(int(fs.shape[0]))
    info["hausdorff"].append([ab, ba])
    return ab, ba


#: the stop rule of the certified bound (:func:`qjulia.meshing.bound.hausdorff_bounds`): its
#: faces are refined until within BOUND_EPS * max_error of the largest distance known
BOUND_EPS = 0.02


def _judge(info, target, v, f, vs, fs, grid_raw: list, t0: float, max_error: float, vertex_map=None,
           certify: bool = False):
    """Measure a pass that started at t0 (both ways, :func:`_measure`: exact, or with the
    collapse's vertex_map exact over PROTECT_AT * max_error and a bound under it; grid_raw:
    [] or [the raw mesh's TriangleGrid], filled on first use), record it in info and accept
    it (info["simplified"], info["check"]) when it has fewer faces, both sampled maxima are
    within max_error and it passes :func:`check_mesh`; with certify, only when then the
    certified bounds of both one-sided Hausdorff distances
    (:func:`qjulia.meshing.bound.hausdorff_bounds`, recorded in info["hausdorff_bound"],
    None for a pass refused before it) are within max_error too. info["bound"]: the pass's
    :class:`Bounds`, or None (not computed: certify off, or the samples refused it).
    Returns (d_raw, pts, d_pts, sampled max raw -> simplified, sampled max back)."""
    import time
    t1 = time.perf_counter()
    if not grid_raw:
        grid_raw.append(TriangleGrid(v, f))
    d_raw, pts, d_pts = _measure(v, f, vs, fs, grid_raw[0], vertex_map, PROTECT_AT * max_error)
    info["simplify_s"].append(t1 - t0)
    ab, ba = _record(info, target, fs, d_raw, d_pts)
    if certify:
        info.setdefault("hausdorff_bound", []).append(None)
    info["bound"] = None
    if max(ab, ba) <= max_error and fs.shape[0] < f.shape[0]:
        chk = check_mesh(vs, fs)
        ok = chk.ok
        if ok and certify:   # the bound's module (and its kernels' compile) only on this path
            from .bound import hausdorff_bounds
            b = hausdorff_bounds(v, f, vs, fs, vmap=vertex_map, floor=(ab, ba), eps=BOUND_EPS * max_error,
                                 grid_raw=grid_raw[0])
            info["hausdorff_bound"][-1] = [b.ab, b.ba]
            info["bound"] = b
            ok = max(b.ab, b.ba) <= max_error
        if ok:
            info["simplified"] = True
            info["check"] = chk
    info["measure_s"].append(time.perf_counter() - t1)
    return d_raw, pts, d_pts, ab, ba


def simplify_to_error(v, f, max_error: float, *, voxel: float = 1.0, min_faces: int = 200,
                      skip_above: float = 1.0, engine: str = "qem", locked: np.ndarray | None = None,
                      certify: bool = False):
    """Fewest faces within max_error (units of v) of the input, both ways, in at most two
    passes (three with "qem" and certify when pass 2 fails by the certified bound alone); the
    sampled distances (:mod:`qjulia.meshing.distance`): every raw vertex to the
    simplified surface, every simplified vertex, centroid and edge midpoint to the raw
    surface, exact (with "qem", a raw vertex's distance is exact wherever it exceeds
    PROTECT_AT * max_error and a true upper bound under that elsewhere, from the faces
    around the vertex it was collapsed into: the measured maximum is never under the exact
    one, and equal to it once over PROTECT_AT * max_error).

    engine "qem" (:func:`qjulia.meshing.simplify.simplify_qem`): pass 1 collapses every edge
    whose quadric cost stays under (QEM_COST_AT * max_error)^2 and keeps both ends' raw
    positions within QEM_NEAR_AT * max_error of the new fan; when some distances exceed
    the bound, pass 2 collapses the raw mesh again with the raw vertices around the outliers
    locked (:func:`_locked_after`, PROTECT_AT of the bound) and the cost cap scaled by
    PASS2_COST * bound / the measured maximum (by 0.5 at most; the certified bound's where it
    was computed); with certify, pass 3 does the same once more, only when pass 2's samples
    were within the bound and its certified bound was not. locked (V,) bool: vertices
    never collapsed (a brick's boundary). voxel, skip_above: unused.

    engine "pymeshlab" (:func:`simplify`, the reference): pass 1 collapses to the face target
    the error model predicts (:func:`predict_faces`, for max_error / voxel voxels; at most
    MAX_PASS1 of the faces), skipped when the model predicts more than skip_above of the
    faces; pass 2 collapses the raw mesh again, to the smaller of two targets (at most
    MAX_PASS2 of the faces): "protect", pass 1's face count plus the protected faces,
    leaving the raw faces around every sample over PROTECT_AT of the bound as they are
    (:func:`_protected_faces`), or "retarget", a face target predicted from pass 1's
    measured maximum (max error ~ 1 / faces, with a 25 % margin).

    A candidate is accepted when it has fewer faces than the input, both sampled one-sided
    Hausdorff distances are within the bound and it passes :func:`check_mesh`: "within
    max_error" then holds at the samples only (points inside the faces may be farther).
    certify (opt-in: mesh.certify_error, ``qjulia mesh --certify-error``): also the
    CERTIFIED upper bounds of both one-sided Hausdorff distances
    (:func:`qjulia.meshing.bound.hausdorff_bounds`: over every point of both surfaces, not
    only the samples, rounding slack included) must be within the bound; so "within
    max_error" holds at every point. When the samples pass and the bound does not, pass 2
    also locks around the faces whose bound is over (:func:`_locked_after`). Without
    certify the bound's module is not imported (none of its kernels compile). Returns
    (v, f, info): the accepted mesh, or the input itself (info["simplified"] False). info:
    engine, passes, targets (face targets; 0 for "qem"), faces, hausdorff: the sampled
    maxima (raw -> simplified, simplified -> raw; points inside the faces may be farther) and, with
    certify only, hausdorff_bound: the certified bounds (None where the samples already
    failed) of each pass in the units of v, pass2 ("protect", "retarget" or "locked"),
    protected faces / locked vertices, seconds per pass (simplify_s, measure_s: the samples,
    and the bound with certify);
    check: the :class:`MeshCheck` of the returned mesh when simplified.
    """
    import time
    if engine not in SIMPLIFIERS:
        raise ValueError(f"simplifier: expected one of {', '.join(SIMPLIFIERS)}, got {engine!r}")
    nf = int(f.shape[0])
    info = {"engine": engine, "passes": 0, "targets": [], "faces": [], "hausdorff": [], "simplified": False,
            "simplify_s": [], "measure_s": []}
    if nf <= min_faces:
        info["skipped"] = f"{nf} faces (at most {min_faces})"
        return v, f, info
    grid_raw: list = []   # the raw mesh's TriangleGrid, built after the first pass (not beside it)
    if engine == "qem":
        lock = np.zeros(v.shape[0], bool) if locked is None else np.array(locked, bool)
        k_cost = QEM_COST_AT
        simplify_qem, settings = _simplifier()
        for p in range(3):
            t0 = time.perf_counter()
            vs, fs, qi = simplify_qem(v, f, settings(max_cost=(k_cost * max_error) ** 2,
                                                     max_dist=QEM_NEAR_AT * max_error), locked=lock)
            d_raw, pts, d_pts, ab, ba = _judge(info, 0, v, f, vs, fs, grid_raw, t0, max_error, qi["vertex_map"],
                                               certify)
            b = info.pop("bound")
            if info["simplified"]:
                return vs, fs, info
            # pass 3 only when pass 2's samples were within the bound and its certified bound was not
            if p == 2 or (p == 1 and b is None):
                break
            lock = lock | _locked_after(f, v.shape[0], d_raw, d_pts, vs.shape[0], fs, qi["vertex_map"],
                                        PROTECT_AT * max_error, b, max_error)
            # and the cost cap lowered by the overshoot (at most halved)
            over = max(ab, ba) if b is None else max(b.ab, b.ba)
            k_cost *= max(0.5, min(1.0, PASS2_COST * max_error / over))
            info["pass2"], info["locked_vertices"] = "locked", int(lock.sum())
        return v, f, info
    e_vox = max_error / voxel
    target = max(min_faces, predict_faces(nf, e_vox))
    if target > skip_above * nf:
        info["skipped"] = f"the error model predicts {target} of {nf} faces for {e_vox:.3g} voxels"
        return v, f, info
    target = min(target, int(MAX_PASS1 * nf))
    protect = None
    for p in range(2):
        t0 = time.perf_counter()
        vs, fs = simplify(v, f, target, protect=protect)
        if signed_volume(vs, fs) < 0:
            fs = np.ascontiguousarray(fs[:, ::-1])
        d_raw, pts, d_pts, ab, ba = _judge(info, target, v, f, vs, fs, grid_raw, t0, max_error, certify=certify)
        b = info.pop("bound")
        if info["simplified"]:
            return vs, fs, info
        if b is not None:   # the samples passed, the bound did not: protect as for the samples
            ab, ba = max(ab, b.ab), max(ba, b.ba)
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

def build_manifold(v, f):
    """(manifold3d.Manifold or None, manifold3d.Error) of a mesh, for every supported
    manifold3d (2.3 to 4.x): 2.x/3.x return a Manifold whose status() names the defect,
    4.x raises ManifoldError (its .code the same enum) from the constructor. v (V, 3) is
    converted to float32; f (F, 3) int32 is viewed as uint32 without a copy, other
    integer dtypes are converted. The Manifold is None exactly when the status is not
    NoError."""
    import manifold3d
    v = np.ascontiguousarray(v, np.float32)
    f = np.ascontiguousarray(f)
    tri = f.view(np.uint32) if f.dtype == np.int32 else np.ascontiguousarray(f, np.uint32)
    try:
        m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v, tri_verts=tri))
    except getattr(manifold3d, "ManifoldError", ()) as e:          # manifold3d >= 4
        code = getattr(e, "code", None)
        return None, code if isinstance(code, manifold3d.Error) else manifold3d.Error.NotManifold
    st = m.status()
    return (m if st == manifold3d.Error.NoError else None), st


def manifold_gate(v, f, *, keep: bool = False) -> dict:
    """Build a manifold3d.Manifold (:func:`build_manifold`) and raise MeshError unless its
    status is NoError.

    v (V, 3) float32 is used as it is (other dtypes are converted); f (F, 3) int32 or
    uint32 is viewed as uint32 without a copy. Returns {"manifold_status": name}, and
    "manifold": the Manifold itself when keep (for slices, so it is built once); genus,
    volume and area come from :func:`check_mesh`, not from here.
    """
    m, st = build_manifold(v, f)
    if m is None:
        raise MeshError(f"manifold3d rejected the mesh: {st.name}")
    return {"manifold_status": st.name, **({"manifold": m} if keep else {})}
