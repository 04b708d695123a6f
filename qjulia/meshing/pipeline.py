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
from pathlib import Path

import numpy as np

from ..fractal.classify import is_dust
from ..io.files import InputError, OutputSet, check_file_record, check_outputs, read_json
from ..io.progress import Reporter, reporter
from ..fractal.params import pack_julia
from ..march.detail import resolve_iterations
from ..march.palette import orbit_colors
from ..march.tracer import point_values, warm_up
from ..scene import Scene
from . import printprep, repair
from .export import MESH_FORMATS, encode_mesh
from .extract import mesh_blocks, mesh_dense
from .sampling import Grid, sample_dense, sample_sparse

__all__ = ["MeshResult", "mesh", "mesh_grid", "mesh_level", "sidecar", "output_paths", "read_sidecar"]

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
    scene: Scene | None = None               # the scene that was meshed (for the sidecar)

    def to_scene(self, v_mm: np.ndarray) -> np.ndarray:
        return (np.asarray(v_mm, np.float64) - self.offset) / self.scale

    def save(self, path: str | Path, *, json: str | Path | None = None, progress: Reporter | None = None) -> Path:
        """Write the mesh (format by extension: .stl .glb .3mf .ply .obj; vertex colours
        in GLB and PLY), its JSON sidecar PATH.json (see :func:`sidecar`) that ``qjulia
        validate`` reads, and with json the stats alone there, as one output set
        (:class:`qjulia.io.files.OutputSet`: all written or none; the sidecar renamed last).
        Raises qjulia.io.files.OutputError for a bad path before writing anything.
        progress: a phase "write" over the files."""
        out, side, js = output_paths(path, json)
        rep = reporter(progress)
        ph = rep.phase("write", total=3 if js else 2, unit="file")
        tx = OutputSet()
        tx.add(out, encode_mesh(out.suffix, self.vertices, self.faces, self.colors), allowed=tuple(MESH_FORMATS))
        ph.advance()
        if js is not None:
            tx.add_json(js, self.stats)
        tx.add_json(side, lambda: sidecar(self, out, file=tx.record(out)))
        tx.commit()
        rep.end()
        return out


def output_paths(path: str | Path, json: str | Path | None = None) -> tuple[Path, Path, Path | None]:
    """(mesh, sidecar PATH.json, stats json or None), each checked as an output
    (qjulia.io.files.OutputError before any work when one cannot be written)."""
    side = Path(str(path) + ".json")
    out, side, *js = check_outputs((path, tuple(MESH_FORMATS)), (side, (".json",)), (json, (".json",)))
    return out, side, (js[0] if js else None)


def read_sidecar(mesh_path: str | Path) -> dict:
    """The sidecar PATH.json of a mesh written by :meth:`MeshResult.save`, checked against the
    mesh file: InputError (one line) when it is missing, unreadable, or records another file
    size or SHA-256 than the mesh's. Sidecars written before the record existed are returned
    with ``"file": None``."""
    side = Path(str(mesh_path) + ".json")
    if not side.is_file():
        raise InputError(f"{side}: sidecar not found; validate needs the level and mm-to-scene mapping "
                         "that qjulia mesh writes next to the mesh")
    meta = read_json(side, "qjulia mesh sidecar")
    if not isinstance(meta, dict) or not isinstance(meta.get("stats"), dict):
        raise InputError(f"{side}: not a qjulia mesh sidecar (no stats)")
    if meta.get("file") is None:
        meta["file"] = None
    else:
        check_file_record(mesh_path, meta["file"], side)
    return meta


def sidecar(result: MeshResult, output: str | Path, *, file: dict | None = None) -> dict:
    """The mesh's JSON sidecar: output path, the mesh file's record (file: {"size", "sha256"},
    from qjulia.io.files.file_record), the scene, stats (incl. the mm-to-scene mapping
    scale_mm_per_unit / offset_mm, level, voxel, iterations), warnings and library versions."""
    import manifold3d
    import pymeshlab
    import skimage
    import trimesh
    from .._version import __version__
    return {"output": str(output), "file": file,
            "scene": result.scene.to_dict() if result.scene is not None else None,
            "stats": result.stats, "warnings": result.warnings,
            "versions": {"qjulia": __version__, "numpy": np.__version__, "scikit-image": skimage.__version__,
                         "trimesh": trimesh.__version__, "pymeshlab": getattr(pymeshlab, "__version__", "?"),
                         "manifold3d": getattr(manifold3d, "__version__", "?")}}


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


#: fewest voxels across the set's bounding ball that still make a mesh of it, not of the grid
MIN_VOXELS_ACROSS = 4
#: bounds beyond this many times the slice's escape radius waste most of the grid: warn
WIDE_BOUNDS = 2.0


def check_grid(scene: Scene, grid: Grid, level: float) -> list[str]:
    """Before any sampling: repair.MeshError when the surface's bounding ball (radius
    sqrt(R(c)^2 - slice^2) + level) spans fewer than MIN_VOXELS_ACROSS voxels (the mesh would
    be a few faces of the grid, not the set); a warning (returned) when the bounds' half-size
    is more than WIDE_BOUNDS times that radius (the voxel is that much coarser than needed)."""
    r = scene.julia.slice_radius + level
    across = 2.0 * r / grid.h
    half = grid.n * grid.h / 2
    if across < MIN_VOXELS_ACROSS:
        raise repair.MeshError(
            f"mesh.bounds {half:.4g} makes a voxel of {grid.h:.4g} scene units, so the set (radius {r:.4g}) "
            f"spans {across:.2g} voxels and the mesh would be a few faces; use bounds \"auto\" or at most "
            f"{r * grid.n / MIN_VOXELS_ACROSS:.4g}, or raise the resolution")
    if half > WIDE_BOUNDS * r:
        return [f"mesh.bounds {half:.4g} is {half / r:.3g} times the set's radius {r:.4g}: the voxel "
                f"({grid.h:.4g}) is that much coarser than with bounds \"auto\""]
    return []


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
         colors: bool | str = False, progress: Reporter | None = None,
         iterations: int | None = None) -> MeshResult:
    """Mesh the iso-surface DE = level of the scene's Julia set.

    target_faces / max_error (voxels) override mesh.target_faces / mesh.max_error;
    max_error_mm is the same bound in millimetres at print.size_mm;
    simplify=False skips simplification. Raises repair.MeshError when there is
    no surface in the bounds or no valid mesh can be made, or (before any work) when the
    voxel is too coarse for the set (see :func:`check_grid`). progress: phases (detail),
    sample, extract, clean, (simplify), check, (colors) (qjulia.io.progress).
    """
    rep = reporter(progress)
    warm_up()
    ms = scene.mesh
    n = int(resolution or ms.resolution)
    grid = mesh_grid(scene, n)
    level = mesh_level(scene, grid)
    warnings = check_grid(scene, grid, level)
    auto = None
    if iterations is None and scene.julia.iterations == "auto":
        rep.phase("detail", unit=None)
    if iterations is None:
        it, auto = resolve_iterations(scene, "mesh", voxel=grid.h, level=level)
    else:
        it = int(iterations)
    P = pack_julia(scene.julia, it)
    dust = is_dust(scene.julia.c)
    t0 = time.perf_counter()
    if n < 48:  # the seed lines alone cost about as much as the dense grid here
        dense = True
    if dense:
        rep.phase("sample", total=1, unit="grid")
        vals = sample_dense(grid, P, level)
        rep.phase("extract", total=1, unit="grid")
        vi, fi = mesh_dense(vals)
        sstats = {"de_evals": int(grid.dense_samples), "active_blocks": 0}
        del vals
    else:
        sf = sample_sparse(grid, P, level, bs=ms.block, step_scale=0.25 if dust else 0.5,
                           progress=rep.phase("sample", unit="sub-block"))
        sstats = dict(sf.stats)
        vi, fi = mesh_blocks(sf.origins, sf.values, n, active=sf.active,
                             progress=rep.phase("extract", total=len(sf.origins), unit="block"))
        del sf
    t_sample = time.perf_counter() - t0
    if fi.shape[0] == 0:
        raise repair.MeshError(f"no surface in bounds (half-size {grid.n * grid.h / 2:.4g}, level {level:.4g}): "
                               "the field has one sign everywhere")
    cap = np.any((vi < 1.0) | (vi > grid.n - 1.0), axis=1)
    if cap.all():
        raise repair.MeshError(f"no surface in bounds: level {level:.4g} encloses the whole box "
                               f"(half-size {grid.n * grid.h / 2:.4g}); only the cap at the bounds was found")
    rep.phase("clean", total=fi.shape[0], unit="face")
    v = grid.lo + vi * grid.h
    v, f, n_degen = repair.remove_degenerate(v, fi)
    if dust:  # pieces are the outer shells (positive volume); cavities inside them are not pieces
        bodies, voids = repair.shell_counts(v, f)
    v, f, kept, dropped, sizes = repair.keep_components(v, f, keep=ms.keep, min_faces=ms.min_component_faces)
    if dust:
        warnings.append(f"c is dust (a totally disconnected set): found {bodies} pieces "
                        f"({voids} internal voids), kept {kept} mesh components")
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
        rep.phase("simplify", total=f.shape[0], unit="face")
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
    rep.phase("check", total=f.shape[0], unit="face")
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
        rep.phase("colors", total=vm.shape[0], unit="vertex")
        col = vertex_colors(scene, (vm - offset) / scale, P, "trap" if colors is True else str(colors))
    rep.end()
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
    return MeshResult(vm, f, col, scale, offset, level, grid.h, stats, warnings, raw_v, raw_f, scene=scene)


def vertex_colors(scene: Scene, v_scene: np.ndarray, P: np.ndarray, by: str = "trap") -> np.ndarray:
    """RGBA uint8 (V, 4) from the render palette at the vertices (scene units), by the
    orbit trap (min |q| / R(c)) or by the iteration count to escape (n / max iterations)."""
    _, n, trap = point_values(v_scene, P)
    return orbit_colors(n, trap, by=by, escape_radius=scene.julia.escape_radius, max_iterations=int(P[20]))
