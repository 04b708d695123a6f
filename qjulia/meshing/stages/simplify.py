"""The simplify stage: to the job's goal (a face target or an error bound measured both ways),
in millimetres at the raw scale, kept only when the result passes the mesh check
(:func:`simplify_mesh`, the whole solid of one process); a brick's open piece with its seam
vertices locked (:func:`simplify_locked`, and :func:`simplify_piece`, the QEM a bricked job's
bricks, face-target probes and seam pass run)."""
from __future__ import annotations

import numpy as np

from .. import repair
from .job import MeshJob
from .types import Solid

#: a brick piece under this many faces is not simplified (too little to gain)
MIN_SIMPLIFY_FACES = 200
#: :func:`simplify_piece` cuts a piece into slabs of about this many faces (at most MAX_SLABS),
#: collapsed in parallel on numba's threads (a function of the size alone: the same output
#: with any number of threads)
PIECE_SLAB_FACES = 60_000
MAX_SLABS = 16


def simplify_piece(v: np.ndarray, f: np.ndarray, tolerance: float, *, locked: np.ndarray | None = None,
                   ref: tuple | None = None, points: np.ndarray | None = None, back=None,
                   min_faces: int = MIN_SIMPLIFY_FACES) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Simplify a mesh piece, open or closed, within tolerance both ways with the project's
    QEM (:func:`qjulia.meshing.simplify.simplify_qem`, the settings of
    :func:`qjulia.meshing.repair.simplify_to_error`'s "qem" engine): THE simplification of a
    brick and of a seam (never pymeshlab: that stays opt-in, in one process).

    v (V, 3) float64 and tolerance in the same units (mm here); f (F, 3) int32 outward;
    locked (V,) bool: vertices kept where they are with all their edges (the vertices on
    open edges are locked anyway). The error is measured exactly
    (:class:`qjulia.meshing.distance.TriangleGrid`): every output vertex, centroid and edge
    midpoint to the reference surface ref = (vertices, faces) (default: the input), and
    every point of points (P, 3) (default: the input vertices) to the output, by back(vs, fs,
    src) -> (P,) distances when given (the seam pass measures against the whole mesh
    around the piece). Over the bound, a second pass locks the input vertices around
    the outliers (repair.PROTECT_AT of the bound, repair.PROTECT_RINGS rings) and lowers
    the cost cap (as repair.simplify_to_error); failing that the input is kept.

    A pass is accepted when it has fewer faces, both maxima are within the bound, and it
    keeps every open edge exactly (the same vertices in the same direction: the seam the
    neighbour stitches to) and adds no non-manifold, misoriented or degenerate edge
    (:func:`repair.check_mesh`). Returns (vertices (V', 3) float64, faces (F', 3) int32,
    source (V',) int64: the input vertex each output vertex is, info: simplified (False:
    the input itself), passes, faces (per pass), hausdorff [output <- points, output ->
    ref] of the accepted pass (0 when not simplified), locked (count))."""
    from scipy.spatial import cKDTree

    from ..distance import TriangleGrid, sample_sources, surface_samples
    from ..simplify import SimplifySettings, simplify_qem
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int32)
    nv, nf = v.shape[0], int(f.shape[0])
    ident = np.arange(nv, dtype=np.int64)
    lock = np.zeros(nv, bool) if locked is None else np.array(locked, bool)
    info = {"simplified": False, "passes": 0, "faces": [], "hausdorff": [0.0, 0.0], "locked": int(lock.sum())}
    if nf < min_faces or lock[f].all():
        return v, f, ident, info
    pts_in = v if points is None else np.asarray(points, np.float64)
    grid_ref = TriangleGrid(*(ref if ref is not None else (v, f)))
    before = repair.check_mesh(v, f, components=0)
    open_in = _open_edges(f, nv)
    k_cost = repair.QEM_COST_AT
    tree = None
    # slabs collapsed in parallel (numba threads) from a piece of PIECE_SLAB_FACES faces up: a
    # brick is smaller than a whole mesh, whose slabs simplify_qem sizes for one process
    slabs = int(max(1, min(MAX_SLABS, nf // PIECE_SLAB_FACES)))
    for p in range(2):
        vs, fs, qi = simplify_qem(v, f, SimplifySettings(max_cost=(k_cost * tolerance) ** 2,
                                                         max_dist=repair.QEM_NEAR_AT * tolerance), locked=lock,
                                  bricks=slabs)
        src = qi["source"]
        if fs.shape[0] == 0:
            break
        d_in = back(vs, fs, src) if back is not None else TriangleGrid(vs, fs).distances(pts_in)
        samples = surface_samples(vs, fs)
        d_out = grid_ref.distances(samples)
        err = [float(d_in.max(initial=0.0)), float(d_out.max(initial=0.0))]
        info["passes"] += 1
        info["faces"].append(int(fs.shape[0]))
        info.setdefault("errors", []).append(err)
        if max(err) <= tolerance and fs.shape[0] < nf:
            chk = repair.check_mesh(vs, fs, components=0)
            if (chk.boundary_edges == before.boundary_edges and chk.nonmanifold_edges == 0
                    and chk.misoriented_edges == 0 and chk.degenerate_faces == 0
                    and np.array_equal(_open_edges(src[fs], nv), open_in)):
                info.update(simplified=True, hausdorff=err, vertex_map=qi["vertex_map"])
                return vs, fs, src, info
            info["rejected"] = str(chk)
            break
        if p == 1:
            break
        # pass 2: the input vertices around the outliers locked, the cost cap lowered
        limit = repair.PROTECT_AT * tolerance
        bad = np.zeros(nv, bool)
        far = d_in > limit
        if far.any():
            if points is None:
                bad[far] = True
            else:
                if tree is None:
                    tree = cKDTree(v)
                bad[np.asarray(tree.query(pts_in[far], k=min(4, nv))[1]).ravel()] = True
        hit = np.zeros(vs.shape[0], bool)
        hit[sample_sources(vs.shape[0], fs, np.flatnonzero(d_out > limit)).ravel()] = True
        vmap = qi["vertex_map"]
        hit[vmap[bad]] = True           # and whatever was collapsed into the same survivor
        bad |= hit[vmap]
        for _ in range(repair.PROTECT_RINGS):
            bad[f[bad[f].any(axis=1)].ravel()] = True
        lock = lock | bad
        k_cost *= max(0.5, min(1.0, repair.PASS2_COST * tolerance / max(max(err), 1e-300)))
        info["locked"] = int(lock.sum())
    return v, f, ident, info



def _open_edges(faces: np.ndarray, nv: int) -> np.ndarray:
    """Sorted int64 keys a * nv + b of the directed edges (a, b) of faces (F, 3) used once
    (in either direction): a brick piece's open boundary, which its neighbour's must match
    exactly. (One sort of the undirected keys: numpy's isin over 3F keys cost seconds.)"""
    f = np.asarray(faces, np.int64)
    a = f.ravel()
    b = f[:, [1, 2, 0]].ravel()
    und = np.minimum(a, b) * nv + np.maximum(a, b)
    order = np.argsort(und, kind="stable")
    u = und[order]
    once = np.ones(u.size, bool)
    if u.size > 1:
        dup = u[1:] == u[:-1]
        once[1:] &= ~dup
        once[:-1] &= ~dup
    k = order[once]
    return np.sort(a[k] * nv + b[k])


def simplify_locked(v: np.ndarray, f: np.ndarray, tolerance_mm: float, *, k_mm: float,
                    locked: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """A brick's simplification: the open piece v (V, 3) float64 scene units, f (F, 3) int32
    outward, simplified within tolerance_mm both ways in millimetres at k_mm mm per scene unit
    (:func:`simplify_piece`) with the vertices locked (V,) bool (its boundary planes and seam
    band) kept where they are, at their raw positions bit for bit (the neighbour stitches to
    them by grid-edge key). Returns (vertices (V', 3) float64 scene units, faces (F', 3)
    int32, source (V',) int64 the input vertex of each vertex, info as simplify_piece's);
    the input itself when info["simplified"] is False."""
    vs_mm, fs, src, info = simplify_piece(v * k_mm, f, tolerance_mm, locked=locked)
    if not info["simplified"]:
        return v, f, src, info
    vs = vs_mm / k_mm
    keep = locked[src]
    vs[keep] = v[src[keep]]          # locked: the raw positions, bit for bit
    return vs, fs, src, info


def simplify_mesh(v: np.ndarray, f: np.ndarray, *, k_mm: float, target_faces: int = 0,
                  tolerance_mm: float | None = None, voxel_mm: float = 1.0, engine: str = "qem",
                  skip_above: float = 1.0, certify: bool = False,
                  components: int | None = None) -> tuple[np.ndarray, np.ndarray, dict, repair.MeshCheck | None]:
    """Simplify a closed solid v (V, 3) float64 scene units, f (F, 3) int32 outward, in
    millimetres at k_mm mm per scene unit (pymeshlab's collapse is not scale-free; its error
    model was measured there): to target_faces faces (> 0: repair.simplify_faces), else within
    tolerance_mm both ways (repair.simplify_to_error; voxel_mm the voxel in mm, skip_above
    its skip rule, certify: judged by the certified bound); engine "qem" or "pymeshlab".
    Returns (vertices (V', 3) float64 mm, faces (F', 3), info (the simplifier's record; with a
    tolerance also max_error_mm, hausdorff_method, hausdorff_sampled_mm and hausdorff_mm per
    pass), check: repair.check_mesh of the result with the components expected (None when
    nothing was simplified; keep the result only when check.ok)). Raises repair.SimplifyError."""
    if target_faces > 0:
        vs, fs = repair.simplify_faces(v * k_mm, f, target_faces, engine=engine)
        sinfo = {"engine": engine, "target_faces": int(target_faces)}
    else:
        vs, fs, sinfo = repair.simplify_to_error(v * k_mm, f, tolerance_mm, voxel=voxel_mm, engine=engine,
                                                 skip_above=skip_above, certify=certify)
        sinfo["max_error_mm"] = tolerance_mm
        sinfo["hausdorff_method"] = "certified" if certify else "sampled"
        sinfo["hausdorff_sampled_mm"] = sinfo.pop("hausdorff")
        sinfo["hausdorff_mm"] = sinfo.pop("hausdorff_bound") if certify else sinfo["hausdorff_sampled_mm"]
    chk = None
    if target_faces > 0 or sinfo["simplified"]:
        chk = sinfo.pop("check", None) or repair.check_mesh(vs, fs, components=components)
    return vs, fs, sinfo, chk


def simplify_solid(job: MeshJob, s: Solid) -> Solid:
    """Simplify to the goal (:class:`Goal`; :func:`simplify_mesh`): a face target or an error
    bound measured both ways, in millimetres at the raw scale; the result is kept only when it
    passes repair.check_mesh (else a warning and the unsimplified mesh). s.raw keeps the mesh
    before it."""
    s.extra.pop("_subs", None)
    scene, grid = job.scene, job.grid
    tf, tol_mm, default_tol = job.goal.resolve(scene, grid.h, s.k_mm)
    engine = scene.mesh.simplifier if job.goal.engine is None else str(job.goal.engine)
    s.raw = (s.vertices, s.faces)
    s.tolerance_mm = tol_mm
    k_mm = s.k_mm
    if tf > 0 or tol_mm is not None:
        job.rep.phase("simplify", total=s.faces.shape[0], unit="face")
        try:
            if tf > 0:
                certify = False   # (a face target has no bound to certify)
            else:
                certify = bool(scene.mesh.certify_error)
            vs, fs, sinfo, chk = simplify_mesh(s.vertices, s.faces, k_mm=k_mm, target_faces=tf, tolerance_mm=tol_mm,
                                               voxel_mm=grid.h * k_mm, engine=engine,
                                               skip_above=repair.MIN_GAIN if default_tol else 1.0, certify=certify,
                                               components=s.components)
            s.simplify = sinfo
            if chk is not None:
                if chk.ok:
                    s.vertices, s.faces, s.simplified = vs / k_mm, fs, True
                    s.last = "the simplified mesh"
                    if "hausdorff_mm" in sinfo:
                        at = len(sinfo["faces"]) - 1   # the accepted pass: the last one measured
                        s.hausdorff_mm = sinfo["hausdorff_mm"][at]
                        s.extra["hausdorff_sampled_mm"] = [float(x) for x in sinfo["hausdorff_sampled_mm"][at]]
                        s.extra["hausdorff_method"] = sinfo["hausdorff_method"]
                else:
                    job.warnings.append(f"simplification broke the mesh ({chk}); exporting the unsimplified mesh")
        except repair.SimplifyError as e:  # never export a broken result: fall back, say so
            job.warnings.append(f"simplification failed ({e}); exporting the unsimplified mesh")
    s.n_simplified = int(s.faces.shape[0])   # (the flat base changes the count)
    job.lap("simplify")
    return s
