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
from ..fractal.params import pack_julia
from ..io.files import InputError, OutputSet, check_file_record, check_outputs, read_json
from ..io.progress import Reporter, reporter
from ..march.detail import resolve_iterations
from ..march.palette import orbit_colors
from ..march.tracer import point_values
from ..scene import Scene
from . import printprep, repair
from .export import MESH_FORMATS, encode_mesh
from .extract import march_blocks, mesh_dense, weld_blocks
from .sampling import Grid, sample_dense, sample_sparse

__all__ = ["MeshResult", "mesh", "mesh_grid", "mesh_level", "sidecar", "output_paths", "read_sidecar", "check_grid"]

log = logging.getLogger(__name__)


@dataclass
class MeshResult:
    """vertices (V, 3) float64 mm; faces (F, 3) int32 outward; colors (V, 4) uint8 or None;
    vertices_f32: the float32 rounding of vertices that the manifold gate checked and the
    writers export.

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
    vertices_f32: np.ndarray | None = None
    scene: Scene | None = None               # the scene that was meshed (for the sidecar)

    def to_scene(self, v_mm: np.ndarray) -> np.ndarray:
        return (np.asarray(v_mm, np.float64) - self.offset) / self.scale

    def save(self, path: str | Path, *, json: str | Path | None = None, progress: Reporter | None = None) -> Path:
        """Write the mesh (format by extension: .stl .glb .3mf .ply .obj; vertex colours
        in GLB and PLY; the float32 vertices the manifold gate checked), its JSON sidecar
        PATH.json (see :func:`sidecar`) that ``qjulia validate`` reads, and with json the
        stats alone there, as one output set (:class:`qjulia.io.files.OutputSet`: all written
        or none; the sidecar renamed last). stats["phase_s"]["write"] gets the write's seconds.
        Raises qjulia.io.files.OutputError for a bad path before writing anything.
        progress: a phase "write" over the files."""
        out, side, js = output_paths(path, json)
        rep = reporter(progress)
        t0 = time.perf_counter()
        ph = rep.phase("write", total=3 if js else 2, unit="file")
        tx = OutputSet()
        v = self.vertices_f32 if self.vertices_f32 is not None else self.vertices
        tx.add(out, encode_mesh(out.suffix, v, self.faces, self.colors), allowed=tuple(MESH_FORMATS))
        ph.advance()
        self.stats.setdefault("phase_s", {})["write"] = time.perf_counter() - t0
        if js is not None:
            tx.add_json(js, self.stats)
        tx.add_json(side, lambda: sidecar(self, out, file=tx.record(out)))
        tx.commit()
        rep.end()
        return out


def _versions() -> dict:
    """Versions of the libraries behind the mesh, from the installed metadata (no imports)."""
    from importlib.metadata import PackageNotFoundError, version

    from .._version import __version__
    out = {"qjulia": __version__}
    for name in ("numpy", "scikit-image", "trimesh", "pymeshlab", "manifold3d"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "?"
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
    scale_mm_per_unit / offset_mm, level, voxel, iterations, phase_s), warnings and library
    versions."""
    return {"output": str(output), "file": file,
            "scene": result.scene.to_dict() if result.scene is not None else None,
            "stats": result.stats, "warnings": result.warnings, "versions": _versions()}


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


def mesh(scene: Scene, *, resolution: int | None = None, dense: bool = False,
         target_faces: int | None = None, max_error: float | None = None, max_error_mm: float | None = None,
         simplify: bool = True, simplifier: str | None = None, manifold_gate: bool | None = None,
         colors: bool | str = False, progress: Reporter | None = None,
         iterations: int | None = None) -> MeshResult:
    """Mesh the iso-surface DE = level of the scene's Julia set.

    Simplification goal, first that applies: target_faces, max_error (voxels) or
    max_error_mm (mm at print.size_mm), mesh.target_faces, mesh.max_error, and by
    default print.tolerance_mm (the error bounds are measured, both ways, see
    :func:`repair.simplify_to_error`); simplify=False keeps the raw mesh. simplifier:
    "qem" or "pymeshlab" (default mesh.simplifier; see repair.SIMPLIFIERS). The export
    gate is :func:`repair.export_gate` on the float32 vertices that are written, with
    manifold3d as a second gate when manifold_gate (default mesh.manifold_gate);
    stats["gate"] says which ran. Raises repair.MeshError when there is no surface in
    the bounds or no valid mesh can be made, or (before any work) when the voxel is too
    coarse for the set (see :func:`check_grid`). progress: phases (detail), sample, extract,
    clean, (simplify), check, (colors) (qjulia.io.progress).

    stats["phase_s"]: seconds per phase (detail: the iterations probe; sample,
    extract (marching cubes), weld, clean, simplify (with its error measurement),
    check (the export gate); the CLI adds write).
    """
    rep = reporter(progress)
    tic = time.perf_counter()
    phase: dict[str, float] = {}
    clock = [tic]

    def lap(name: str) -> None:
        now = time.perf_counter()
        phase[name] = phase.get(name, 0.0) + now - clock[0]
        clock[0] = now

    ms = scene.mesh   # (no render warm-up: numba loads only the kernels a phase calls)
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
    lap("detail")
    if n < 48:  # the seed lines alone cost about as much as the dense grid here
        dense = True
    if dense:
        rep.phase("sample", total=1, unit="grid")
        vals = sample_dense(grid, P, level)
        sstats = {"de_evals": int(grid.dense_samples), "active_blocks": 0}
        lap("sample")
        rep.phase("extract", total=1, unit="grid")
        vi, fi = mesh_dense(vals)
        del vals
        lap("extract")
        lap("weld")   # the dense grid's vertices are unique already
    else:
        sf = sample_sparse(grid, P, level, bs=ms.block, step_scale=0.25 if dust else 0.5,
                           progress=rep.phase("sample", unit="sub-block"))
        sstats = dict(sf.stats)
        lap("sample")
        vb, fb, bd = march_blocks(sf.origins, sf.values, active=sf.active,
                                  progress=rep.phase("extract", total=len(sf.origins), unit="block"))
        del sf
        lap("extract")
        vi, fi = weld_blocks(vb, fb, bd, n)
        del vb, fb, bd
        lap("weld")
    t_sample = time.perf_counter() - tic - phase["detail"]
    if fi.shape[0] == 0:
        raise repair.MeshError(f"no surface in bounds (half-size {grid.n * grid.h / 2:.4g}, level {level:.4g}): "
                               "the field has one sign everywhere")
    cap = np.any((vi < 1.0) | (vi > grid.n - 1.0), axis=1)
    if cap.all():
        raise repair.MeshError(f"no surface in bounds: level {level:.4g} encloses the whole box "
                               f"(half-size {grid.n * grid.h / 2:.4g}); only the cap at the bounds was found")
    del cap
    rep.phase("clean", total=fi.shape[0], unit="face")
    vi *= grid.h
    vi += grid.lo
    c = repair.clean(vi, fi, keep=ms.keep, min_faces=ms.min_component_faces)
    del vi, fi
    v, f = c.vertices, c.faces
    if dust:  # pieces are the outer shells (positive volume); cavities inside them are not pieces
        warnings.append(f"c is dust (a totally disconnected set): found {c.bodies} pieces "
                        f"({c.voids} internal voids), kept {c.kept} mesh components")
    volume = c.volume
    if volume < 0:   # marching cubes winds outward; a negative volume means it did not
        f = np.ascontiguousarray(f[:, ::-1])
        volume = -volume
    lap("clean")
    raw_v, raw_f = v, f
    comps = c.kept   # components (topology: the simplifiers keep it)
    # the simplification goal, first that applies (faces, or a bound in voxels or mm)
    default_tol = False
    ext_raw = float((v.max(axis=0) - v.min(axis=0)).max())
    k_mm = scene.print.size_mm / ext_raw          # mm per scene unit at the raw mesh's scale
    tol_mm = None
    if target_faces is not None:
        tf = int(target_faces)
    elif max_error is not None:
        tf, tol_mm = 0, float(max_error) * grid.h * k_mm
    elif max_error_mm is not None:
        tf, tol_mm = 0, float(max_error_mm)
    elif ms.target_faces > 0:
        tf = ms.target_faces
    elif ms.max_error > 0:
        tf, tol_mm = 0, ms.max_error * grid.h * k_mm
    else:   # the default: sized to the printer
        tf, tol_mm = 0, (scene.print.tolerance_mm if scene.print.tolerance_mm > 0 else None)
        default_tol = True
    simplified = False
    sinfo: dict = {}
    engine = ms.simplifier if simplifier is None else str(simplifier)
    if simplify and (tf > 0 or tol_mm is not None):
        rep.phase("simplify", total=f.shape[0], unit="face")
        # the simplifiers run in millimetres (pymeshlab's collapse is not scale-free; its
        # error model was measured there)
        try:
            if tf > 0:
                vs, fs = repair.simplify_faces(v * k_mm, f, tf, engine=engine)
                sinfo = {"engine": engine, "target_faces": int(tf)}
            else:
                vs, fs, sinfo = repair.simplify_to_error(v * k_mm, f, tol_mm, voxel=grid.h * k_mm, engine=engine,
                                                         skip_above=repair.MIN_GAIN if default_tol else 1.0)
                sinfo["max_error_mm"] = tol_mm
                sinfo["hausdorff_mm"] = sinfo.pop("hausdorff")
            if tf > 0 or sinfo["simplified"]:
                chk = sinfo.pop("check", None) or repair.check_mesh(vs, fs, components=c.kept)
                if chk.ok:
                    v, f, simplified = vs / k_mm, fs, True
                else:
                    warnings.append(f"simplification broke the mesh ({chk}); exporting the unsimplified mesh")
        except repair.SimplifyError as e:  # never export a broken result: fall back, say so
            warnings.append(f"simplification failed ({e}); exporting the unsimplified mesh")
    lap("simplify")
    rep.phase("check", total=f.shape[0], unit="face")
    # scale to millimetres, bed at z = 0
    lo, hi = v.min(axis=0), v.max(axis=0)
    scale = scene.print.size_mm / float((hi - lo).max())
    center = 0.5 * (hi + lo)
    offset = np.array([-center[0], -center[1], -lo[2]]) * scale
    vm = v * scale
    vm += offset
    if scene.print.flat_base:
        cut = max(0.02 * float(vm[:, 2].max()), 2.0 * level * scale)
        vm, f = printprep.flat_base(vm, f, cut)
        vm[:, 2] -= vm[:, 2].min()
        offset = offset.copy()
        offset[2] -= cut
        cb = repair.clean(vm, f.astype(np.int32), keep="all", min_faces=0)
        vm, f, comps = cb.vertices, cb.faces, cb.kept
    v32 = vm.astype(np.float32)
    # the gate, on the float32 vertices that are written: raises unless the predicate (and
    # with mesh.manifold_gate manifold3d) accepts
    check, gate = repair.export_gate(
        v32, f, components=comps, manifold=ms.manifold_gate if manifold_gate is None else bool(manifold_gate),
        what="the flat-based mesh" if scene.print.flat_base else "the simplified mesh" if simplified
        else "the marching-cubes mesh")
    area_mm, volume_mm = check.area, check.volume
    lap("check")
    col = None
    if colors:
        rep.phase("colors", total=vm.shape[0], unit="vertex")
        col = vertex_colors(scene, (vm - offset) / scale, P, "trap" if colors is True else str(colors))
        lap("colors")
    elapsed = time.perf_counter() - tic
    stats = {
        "elapsed_s": elapsed,
        "sample_mesh_s": t_sample,
        "phase_s": phase,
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
        "degenerate_removed": c.degenerate_removed,
        "components_kept": c.kept,
        "components_dropped": c.dropped,
        "components": check.components,
        "simplified": simplified,
        "simplify": sinfo,
        "tolerance_mm": tol_mm,
        "watertight": check.watertight,
        "winding_consistent": check.winding_consistent,
        "gate": gate["gate"],
        "manifold_status": gate["manifold_status"],
        "genus": check.genus,
        "volume": volume_mm,
        "area": area_mm,
        "bbox": [[float(x) for x in vm.min(axis=0)], [float(x) for x in vm.max(axis=0)]],
        "volume_scene": volume_mm / scale ** 3,
        "size_mm": scene.print.size_mm,
        "scale_mm_per_unit": scale,
        "offset_mm": [float(x) for x in offset],
        "dust": dust,
        "peak_rss_mb": _peak_rss_mb(),
    }
    if simplified and "hausdorff_mm" in sinfo:
        k = sinfo["faces"].index(int(f.shape[0]))
        stats["hausdorff_mm"] = sinfo["hausdorff_mm"][k]
    if auto is not None:
        stats["iterations_auto"] = auto
    rep.end()
    for w in warnings:
        log.warning(w)
    return MeshResult(vm, f, col, scale, offset, level, grid.h, stats, warnings, raw_v, raw_f, v32, scene=scene)


def vertex_colors(scene: Scene, v_scene: np.ndarray, P: np.ndarray, by: str = "trap") -> np.ndarray:
    """RGBA uint8 (V, 4) from the render palette at the vertices (scene units), by the
    orbit trap (min |q| / R(c)) or by the iteration count to escape (n / max iterations)."""
    _, n, trap = point_values(v_scene, P)
    return orbit_colors(n, trap, by=by, escape_radius=scene.julia.escape_radius, max_iterations=int(P[20]))
