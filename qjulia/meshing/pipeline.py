"""The mesh pipeline: Scene -> bounds -> sparse sampling -> marching cubes -> clean ->
simplify -> manifold gate -> (flat base) -> scale to millimetres.

Output vertices are in millimetres, scaled so the longest side is
``print.size_mm``, centred on x/y with the lowest point at z = 0 (the print
bed). ``MeshResult.to_scene`` maps them back to scene units.
"""
from __future__ import annotations

import logging
import resource
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..fractal.classify import is_dust
from ..fractal.params import pack_julia
from ..march.detail import resolve_iterations
from ..march.palette import orbit_colors
from ..march.tracer import point_values
from ..scene import Scene
from . import printprep, repair
from .extract import mesh_blocks, mesh_dense
from .sampling import Grid, sample_dense, sample_sparse

__all__ = ["MeshResult", "mesh", "mesh_grid", "mesh_level"]

log = logging.getLogger(__name__)


@dataclass
class MeshResult:
    """vertices (V, 3) float64 mm; faces (F, 3) int64 outward; colors (V, 4) uint8 or None.

    scale: mm per scene unit; offset (3,): vertices_mm = scene * scale + offset.
    level: the iso-level in scene units; voxel: grid spacing in scene units.
    """
    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None
    scale: float
    offset: np.ndarray
    level: float
    voxel: float
    stats: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    raw_vertices: np.ndarray | None = None   # before simplification, scene units
    raw_faces: np.ndarray | None = None

    def to_scene(self, v_mm: np.ndarray) -> np.ndarray:
        return (np.asarray(v_mm, np.float64) - self.offset) / self.scale


def mesh_grid(scene: Scene, resolution: int) -> Grid:
    """The sample grid: a cube around the slice's escape ball (or mesh.bounds), n = resolution."""
    ms = scene.mesh
    if ms.bounds == "auto":
        r = scene.julia.slice_radius
        extra = 4.0 * float(ms.level) if not isinstance(ms.level, str) else 0.0
        half = r * (1.0 + 6.0 / resolution) + extra
    else:
        half = float(ms.bounds)
    return Grid.cube(half, resolution)


def mesh_level(scene: Scene, grid: Grid) -> float:
    """The iso-level (scene units): "auto" = half a voxel, raised so strands are at least
    print.min_thickness_mm thick (level = half-thickness; mm per unit taken from the
    grid's extent, which over-estimates the final extent, so the margin is conservative)."""
    ms = scene.mesh
    level = 0.5 * grid.h if ms.level == "auto" else float(ms.level)
    t = scene.print.min_thickness_mm
    if t > 0:
        mm_per_unit = scene.print.size_mm / (grid.n * grid.h)
        level = max(level, 0.5 * t / mm_per_unit)
    return level


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def mesh(scene: Scene, *, resolution: int | None = None, dense: bool = False,
         target_faces: int | None = None, max_error: float | None = None, max_error_mm: float | None = None,
         simplify: bool = True,
         colors: bool | str = False, progress: Callable[[int, int], None] | None = None,
         iterations: int | None = None) -> MeshResult:
    """Mesh the iso-surface DE = level of the scene's Julia set.

    target_faces / max_error (voxels) override mesh.target_faces / mesh.max_error;
    max_error_mm is the same bound in millimetres at print.size_mm;
    simplify=False skips simplification. Raises repair.MeshError when there is
    no surface in the bounds or no valid mesh can be made.
    """
    ms = scene.mesh
    n = int(resolution or ms.resolution)
    grid = mesh_grid(scene, n)
    level = mesh_level(scene, grid)
    auto = None
    if iterations is None:
        it, auto = resolve_iterations(scene, "mesh", voxel=grid.h, level=level)
    else:
        it = int(iterations)
    P = pack_julia(scene.julia, it)
    warnings = []
    dust = is_dust(scene.julia.c)
    t0 = time.perf_counter()
    if n < 48:  # the seed lines alone cost about as much as the dense grid here
        dense = True
    if dense:
        vals = sample_dense(grid, P, level)
        vi, fi = mesh_dense(vals)
        sstats = {"de_evals": int(grid.dense_samples), "active_blocks": 0}
        del vals
    else:
        sf = sample_sparse(grid, P, level, bs=ms.block, step_scale=0.25 if dust else 0.5,
                           progress=progress)
        sstats = dict(sf.stats)
        vi, fi = mesh_blocks(sf.origins, sf.values, n, active=sf.active)
        del sf
    t_sample = time.perf_counter() - t0
    if fi.shape[0] == 0:
        raise repair.MeshError(f"no surface in bounds (half-size {grid.n * grid.h / 2:.4g}, level {level:.4g}): "
                               "the field has one sign everywhere")
    cap = np.any((vi < 1.0) | (vi > grid.n - 1.0), axis=1)
    if cap.all():
        raise repair.MeshError(f"no surface in bounds: level {level:.4g} encloses the whole box "
                               f"(half-size {grid.n * grid.h / 2:.4g}); only the cap at the bounds was found")
    v = grid.lo + vi * grid.h
    v, f, n_degen = repair.remove_degenerate(v, fi)
    v, f, kept, dropped, sizes = repair.keep_components(v, f, keep=ms.keep, min_faces=ms.min_component_faces)
    if dust:
        warnings.append(f"c is dust (a totally disconnected set): found {kept + dropped} pieces, "
                        f"kept {kept}")
    f = repair.orient_outward(v, f)
    raw_check = repair.check_mesh(v, f)
    if not raw_check.ok:
        raise repair.MeshError(f"marching cubes produced an invalid mesh: {raw_check}")
    raw_v, raw_f = v, f
    check = raw_check   # the predicate of the mesh as it stands; re-run after each change
    tf = ms.target_faces if target_faces is None else int(target_faces)
    me = ms.max_error if max_error is None else float(max_error)
    if max_error_mm is not None:  # mm -> voxels with the scale of the unsimplified mesh
        mm_per_unit = scene.print.size_mm / float((v.max(axis=0) - v.min(axis=0)).max())
        me = float(max_error_mm) / (mm_per_unit * grid.h)
    simplified = False
    if simplify and (tf > 0 or me > 0):
        from pymeshlab import PyMeshLabException
        try:
            if tf > 0:
                vs, fs = repair.simplify(v, f, tf)
            else:
                vs, fs = repair.simplify_to_error(v, f, me * grid.h)
            fs = repair.orient_outward(vs, fs)
            chk = repair.check_mesh(vs, fs)
            if chk.ok:
                v, f, simplified, check = vs, fs, True, chk
            else:
                warnings.append(f"simplification broke the mesh ({chk}); exporting the unsimplified mesh")
        except PyMeshLabException as e:  # never export a broken result: fall back, say so
            warnings.append(f"simplification failed ({e}); exporting the unsimplified mesh")
    # scale to millimetres, bed at z = 0
    ext = v.max(axis=0) - v.min(axis=0)
    scale = scene.print.size_mm / float(ext.max())
    center = 0.5 * (v.max(axis=0) + v.min(axis=0))
    offset = np.array([-center[0], -center[1], -v[:, 2].min()]) * scale
    vm = v * scale + offset
    if scene.print.flat_base:
        cut = max(0.02 * float(vm[:, 2].max()), 2.0 * level * scale)
        vm, f = printprep.flat_base(vm, f, cut)
        vm[:, 2] -= vm[:, 2].min()
        offset = offset.copy()
        offset[2] -= cut
        vm, f, _, _, _ = repair.keep_components(vm, f, keep="all", min_faces=0)
        check = repair.check_mesh(vm, f)
        if not check.ok:
            raise repair.MeshError(f"flat base produced an invalid mesh: {check}")
    gate_mm = repair.manifold_gate(vm, f)   # the gate: raises unless manifold3d says NoError
    col = None
    if colors:
        col = vertex_colors(scene, (vm - offset) / scale, P, "trap" if colors is True else str(colors))
    elapsed = time.perf_counter() - t0
    stats = {
        "elapsed_s": elapsed,
        "sample_mesh_s": t_sample,
        "resolution": n,
        "iterations": it,
        "level": level,
        "voxel": grid.h,
        "bounds_half": grid.n * grid.h / 2,
        "de_evals": int(sstats["de_evals"]),
        "dense_evals": int(grid.dense_samples),
        "eval_fraction": sstats["de_evals"] / grid.dense_samples,
        "active_blocks": int(sstats.get("active_blocks", 0)),
        "dense": bool(dense),
        "faces_raw": int(raw_f.shape[0]),
        "faces": int(f.shape[0]),
        "vertices": int(vm.shape[0]),
        "degenerate_removed": n_degen,
        "components_kept": kept,
        "components_dropped": dropped,
        "simplified": simplified,
        "watertight": check.watertight,
        "winding_consistent": check.winding_consistent,
        "manifold_status": gate_mm["manifold_status"],
        "genus": gate_mm["genus"],
        "volume": gate_mm["volume"],
        "area": gate_mm["area"],
        "bbox": gate_mm["bbox"],
        "volume_scene": gate_mm["volume"] / scale ** 3,
        "size_mm": scene.print.size_mm,
        "scale_mm_per_unit": scale,
        "offset_mm": [float(x) for x in offset],
        "dust": dust,
        "peak_rss_mb": _peak_rss_mb(),
    }
    if auto is not None:
        stats["iterations_auto"] = auto
    for w in warnings:
        log.warning(w)
    return MeshResult(vm, f, col, scale, offset, level, grid.h, stats, warnings, raw_v, raw_f)


def vertex_colors(scene: Scene, v_scene: np.ndarray, P: np.ndarray, by: str = "trap") -> np.ndarray:
    """RGBA uint8 (V, 4) from the render palette at the vertices (scene units), by the
    orbit trap (min |q| / R(c)) or by the iteration count to escape (n / max iterations)."""
    _, n, trap = point_values(v_scene, P)
    return orbit_colors(n, trap, by=by, escape_radius=scene.julia.escape_radius, max_iterations=int(P[20]))
