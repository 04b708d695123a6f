"""The mesh pipeline: Scene -> bounds -> sparse sampling -> marching cubes -> clean ->
(thicken) -> simplify -> (flat base) -> scale to millimetres -> (hollow) -> export gate
(the linear predicate; manifold3d opt-in) -> reports.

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
from typing import Callable

import numpy as np

from ..fractal.classify import is_dust
from ..fractal.params import pack_julia
from ..io.files import InputError, OutputSet, Stream, check_file_record, check_outputs, read_json
from ..io.progress import Reporter, compile_tally, phase_clock, reporter
from ..march.detail import resolve_iterations
from ..march.palette import orbit_colors
from ..march.tracer import point_values
from ..scene import Scene
from . import printprep, repair
from .arrays import bounds
from .export import MESH_FORMATS, mesh_stream
from .extract import march_blocks, mesh_dense, weld_blocks
from .sampling import NUDGE, Grid, sample_dense, sample_sparse

__all__ = ["MeshResult", "mesh", "Goal", "MeshJob", "Solid", "Printed", "start", "sample", "extract", "weld", "clean",
           "thicken", "simplify_solid", "flat_base", "scale", "hollow", "gate", "report", "result", "mesh_grid", "mesh_level", "sidecar", "output_paths", "read_sidecar", "check_grid",
           "print_reports", "vertex_colors", "mesh_setup", "cut_flat_base", "to_print_mm",
           "mesh_colors"]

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
    thickness: np.ndarray | None = None      # (V,) wall thickness mm per vertex, when every vertex was measured

    def to_scene(self, v_mm: np.ndarray) -> np.ndarray:
        return (np.asarray(v_mm, np.float64) - self.offset) / self.scale

    def save(self, path: str | Path, *, json: str | Path | None = None, progress: Reporter | None = None,
             extra=()) -> Path:
        """Write the mesh (format by extension: .stl .glb .3mf .ply .obj; vertex colours
        in 3MF, GLB and PLY; the float32 vertices the manifold gate checked; in GLB a material
        from the scene's render look, render.material with its colour keys), its JSON sidecar
        PATH.json (see :func:`sidecar`) that ``qjulia validate`` reads, and with json the
        stats alone there, as one output set (:class:`qjulia.io.files.OutputSet`: all written
        or none; the sidecar renamed last). stats["phase_s"]["write"] gets the write's seconds
        (and ["compile"] the seconds numba spent compiling the writers, on a first run).
        Raises qjulia.io.files.OutputError for a bad path before writing anything.
        progress: a phase "write" over the files. extra: more (path, bytes) files of the same
        command (a preview image) committed in the same set."""
        out, side, js = output_paths(path, json)
        rep = reporter(progress)
        tally = compile_tally()
        t0, c0 = time.perf_counter(), tally.seconds
        ph = rep.phase("write", total=3 if js else 2, unit="file")
        tx = OutputSet()
        v = self.vertices_f32 if self.vertices_f32 is not None else self.vertices
        look = self.scene.render.look() if self.scene is not None else None   # the GLB's material
        stream = mesh_stream(out.suffix, v, self.faces, self.colors, material=look)
        ps = self.stats.setdefault("phase_s", {})

        def write(f):   # streamed into the commit's temporary file, timed there
            stream.write(f)
            ph.advance()
            dc = tally.seconds - c0   # the writers' kernels compiled on a first run: not write time
            ps["write"] = max(0.0, time.perf_counter() - t0 - dc)
            ps["compile"] = ps.get("compile", 0.0) + dc
        tx.add(out, Stream(write), allowed=tuple(MESH_FORMATS))
        for p, data in extra:
            tx.add(p, data)
        if js is not None:
            tx.add_json(js, lambda: self.stats)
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
    """The sample grid: a cube around the slice's escape ball (or mesh.bounds), n = resolution.
    (The same grid with and without thickening, so the two meshes compare sample for
    sample; a ball that reaches the bounds is capped there, and the mesh still closes.)"""
    ms = scene.mesh
    if ms.bounds == "auto":
        r = scene.julia.slice_radius
        extra = 4.0 * float(ms.level) if not isinstance(ms.level, str) else 0.0
        half = r * (1.0 + 6.0 / resolution) + extra
    else:
        half = float(ms.bounds)
    return Grid.cube(half, resolution)


def mesh_level(scene: Scene, grid: Grid) -> float:
    """The iso-level (scene units): "auto" = half a voxel, else mesh.level. (A minimum
    thickness no longer raises the level everywhere: :func:`mesh` thickens the thin parts
    only.)"""
    ms = scene.mesh
    return 0.5 * grid.h if ms.level == "auto" else float(ms.level)


def mesh_setup(scene: Scene, grid: Grid, *, iterations: int | None = None,
               rep: Reporter | None = None) -> tuple[float, list, int, dict | None, np.ndarray, bool]:
    """What every mesh job fixes before sampling: (iso-level (scene units), the grid's
    warnings (:func:`check_grid`, which raises first when the voxel is too coarse),
    iterations, the auto-detail record (None unless iterations = "auto" was resolved), the
    packed parameters P, whether c is dust). rep: the "detail" phase is reported on it."""
    level = mesh_level(scene, grid)
    warnings = check_grid(scene, grid, level)
    auto = None
    if iterations is None and scene.julia.iterations == "auto" and rep is not None:
        rep.phase("detail", unit=None)
    if iterations is None:
        it, auto = resolve_iterations(scene, "mesh", voxel=grid.h, level=level)
    else:
        it = int(iterations)
    return level, warnings, it, auto, pack_julia(scene.julia, it), is_dust(scene.julia.c)


def dust_warning(bodies: int, voids: int, kept: int, genus_bodies, level: float, voxel: float) -> str:
    """The one-line note of a dust mesh (both mesh jobs): the pieces found, and when a body
    has handles (genus > 0; a piece of a dust set has none) that the iso-level bridged
    pieces closer than twice the level into one body, with what keeps them apart.
    genus_bodies: the genus of each body; level and voxel in scene units."""
    msg = (f"c is dust (a totally disconnected set): found {bodies} pieces ({voids} internal voids), "
           f"kept {kept} mesh components")
    g = int(sum(int(x) for x in genus_bodies))
    if g > 0:
        joined = sum(1 for x in genus_bodies if int(x) > 0)
        msg += (f"; {joined} of the bodies have {g} handles in all: the level {level:.3g} "
                f"({level / voxel:.2g} voxel) bridges pieces closer than {2 * level:.3g}, so they print as one "
                "body; a finer --resolution keeps more pieces apart (each doubling halves the level)")
    return msg


def cut_flat_base(v: np.ndarray, f: np.ndarray, level: float):
    """The flat base cut of a closed mesh in scene units (v (V, 3) float64, f (F, 3) int32):
    the plane 2 % of the height above the bottom, at least twice the iso-level
    (:func:`printprep.flat_base`), then cleaned. Returns the repair.Cleaned mesh; the
    export gate (:func:`repair.export_gate`) checks it with the rest of the job."""
    z = v[:, 2]
    cut = max(0.02 * float(z.max() - z.min()), 2.0 * level)
    v, f = printprep.flat_base(v, f, cut)
    return repair.clean(v, f.astype(np.int32), keep="all", min_faces=0)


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


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


#: the thickening's ball radius is T / 2 plus this many voxels: marching cubes puts the
#: surface of a tube one or two voxels across up to a third of a voxel inside (measured on
#: torus tubes 2.7 and 5.3 voxels across: 0.37 and 0.16 voxel short in diameter)
THICKEN_MARGIN_VOX = 0.25
#: the width of the smooth minimum where the balls meet the solid, voxels (0: the plain
#: union, a crease). Measured with tools/bench_print.py at 0 / 0.5 / 1 / 2 voxels: classic at
#: 30 mm, T = 0.8 mm, genus 20 -> 24 / 20 / 25 / 20, volume +2.1 / 2.3 / 2.8 / 4.5 %; dust at
#: 60 mm +7.2 / 8.7 / 12.5 / 23.8 %: half a voxel rounds the crease without growing the part
THICKEN_BLEND_VOX = 0.5
#: recommend --flat-base when the bed contact is below this share of the xy footprint
MIN_CONTACT_SHARE = 0.02


def _sub_blocks(origins: np.ndarray, active: np.ndarray, bs: int) -> np.ndarray:
    """(S, 3) int64 indices (edge bs / 2 cells) of the active sub-blocks of blocks at origins."""
    k, i, j, l = np.nonzero(active)
    return origins[k] // (bs // 2) + np.stack([i, j, l], axis=1)


def _thicken(grid: Grid, P: np.ndarray, level: float, bs: int, subs: np.ndarray, v: np.ndarray,
             f: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """Thicken the parts of the solid (v, f scene units, on grid) thinner than limit (scene
    units): the field smin(f, g) (a polynomial smooth minimum THICKEN_BLEND_VOX voxels wide)
    with g the signed distance to the balls of radius limit / 2 (+ THICKEN_MARGIN_VOX
    voxels) around the thin core (:func:`printprep.thin_core`), marched
    on the sub-blocks subs (S, 3) (the sampler's active ones, or every one for the dense
    path) and those within reach of the balls (:func:`thickened_blocks`). Returns (verts (V, 3) scene units,
    faces (F, 3) int32, info) or the input and info["core_points"] == 0 when nothing is thin."""
    n_ = printprep.vertex_normals(v, f)
    t = printprep.wall_thickness(v, f, n_)
    core = printprep.thin_core(v, n_, t, limit)
    radius = thicken_radius(limit, grid.h)
    info = {"core_points": int(core.shape[0]), "radius": radius}
    if core.shape[0] == 0:
        return v, f, info
    origins, vals, act, added = thickened_blocks(grid, P, level, bs, subs, core, radius)
    vb, fb, bd = march_blocks(origins, vals, active=act)
    del vals
    vi, fi = weld_blocks(vb, fb, bd, grid.n)
    vi *= grid.h
    vi += grid.lo
    info.update(sub_blocks=int(act.sum()), sub_blocks_added=added)
    return vi, fi, info


def thicken_radius(limit: float, h: float) -> float:
    """The thickening balls' radius (scene units) for a limit T (scene units) on a grid of
    spacing h: T / 2 + THICKEN_MARGIN_VOX voxels."""
    return 0.5 * limit + THICKEN_MARGIN_VOX * h


def thicken_reach(radius: float, h: float) -> float:
    """How far from a core point (scene units) the balls' field is evaluated (beyond: no change)."""
    return radius + 2.0 * h


def thickened_blocks(grid: Grid, P: np.ndarray, level: float, bs: int, subs: np.ndarray, core: np.ndarray,
                     radius: float, *, box: tuple | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The thickened field on the blocks to march: the sub-blocks subs (S, 3) int64 and those
    within reach (:func:`thicken_reach`) of the core points core (K, 3) scene units, the field
    re-evaluated on the blocks that hold them (:func:`printprep.field_blocks`), smin with the
    balls' field (radius, scene units) on the blocks that hold a near sub-block. box: (lo, hi
    exclusive) (3,) sub-block indices: only the sub-blocks inside it (a brick's; each sample's
    value depends only on its global index and the core points within reach of it, so two
    bricks agree on the samples they share). Returns (origins (B, 3) int64 first sample
    indices, values (B, bs+1, bs+1, bs+1) float32, active (B, 2, 2, 2) bool, sub-blocks added)."""
    reach = thicken_reach(radius, grid.h)
    # every cube next to a sample within reach is marched, in a block whose samples all see
    # the balls, so the copies of a sample shared by two blocks agree
    near = printprep.blocks_near(core, reach + grid.h, grid.lo, grid.h, bs, grid.n)
    if box is not None:
        near = near[np.all((near >= box[0]) & (near < box[1]), axis=1)]
    allsub = np.unique(np.concatenate([subs, near]), axis=0)
    blk, origins, vals, act = field_on_subs(grid, P, level, bs, allsub)
    m = bs + 1
    # the balls' field only where it can matter: the blocks that hold a near-core sub-block
    hit = np.flatnonzero(np.isin(_block_key(blk), _block_key(near // 2)))
    ar = np.arange(m)
    cell = np.stack(np.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3)
    idx = (origins[hit][:, None, :] + cell[None]).reshape(-1, 3)
    g = printprep.ball_field(grid.lo + idx * grid.h, core, radius, reach=reach)
    sub = vals[hit].reshape(-1)
    k = THICKEN_BLEND_VOX * grid.h
    if k > 0:   # polynomial smooth minimum: a fillet where a tube meets the surface
        gap = np.maximum(k - np.abs(sub - g), 0.0)
        sub[:] = (np.minimum(sub, g) - gap * gap / (4.0 * k)).astype(np.float32)
    else:
        np.minimum(sub, g.astype(np.float32), out=sub)
    small = np.abs(sub) < NUDGE * grid.h          # the nudge off the level, as in the sampler
    sub[small] = np.where(sub[small] < 0, -NUDGE * grid.h, NUDGE * grid.h)
    sub[np.any((idx <= 0) | (idx >= grid.n), axis=1)] = grid.h   # the outer layer stays outside
    vals[hit] = sub.reshape(-1, m, m, m)
    return origins, vals, act, int(allsub.shape[0] - subs.shape[0])


def field_on_subs(grid: Grid, P: np.ndarray, level: float, bs: int,
                  subs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sampler's field (:func:`printprep.field_blocks`) on the blocks holding the unique
    sub-blocks subs (S, 3) int64: (block indices (B, 3) int64, origins (B, 3) int64 first
    sample indices, values (B, bs+1, bs+1, bs+1) float32, active (B, 2, 2, 2) bool: the
    sub-blocks of subs)."""
    blk, inv = np.unique(subs // 2, axis=0, return_inverse=True)
    act = np.zeros((blk.shape[0], 2, 2, 2), bool)
    loc = subs - 2 * blk[inv.ravel()]
    act[inv.ravel(), loc[:, 0], loc[:, 1], loc[:, 2]] = True
    origins = blk * bs
    vals = printprep.field_blocks(origins, bs + 1, grid.lo, grid.h, grid.n, P, level, NUDGE * grid.h)
    return blk, origins, vals, act


def thicken_limit(min_thickness_mm: float, size_mm: float, k_mm: float) -> float:
    """The thickness limit T in scene units at k_mm mm per scene unit (the raw mesh's scale),
    with room for the extent the thickening adds."""
    return min_thickness_mm / k_mm * (1.0 + min_thickness_mm / size_mm)


def _block_key(b: np.ndarray) -> np.ndarray:
    return (b[:, 0] * (1 << 21) + b[:, 1]) * (1 << 21) + b[:, 2]


#: fewest voxels across the set's bounding ball that still make a mesh of it, not of the grid
MIN_VOXELS_ACROSS = 4
#: bounds beyond this many times the slice's escape radius waste most of the grid: warn
WIDE_BOUNDS = 2.0
#: iso-levels above this share of the slice's escape radius round the set into a blob: warn;
#: above the radius itself (the surface farther from the set than the set is wide): refuse
BLOB_LEVEL = 0.1


def check_grid(scene: Scene, grid: Grid, level: float) -> list[str]:
    """Before any sampling: repair.MeshError when the surface's bounding ball (radius
    sqrt(R(c)^2 - slice^2) + level) spans fewer than MIN_VOXELS_ACROSS voxels (the mesh would
    be a few faces of the grid, not the set); a warning (returned) when the bounds' half-size
    is more than WIDE_BOUNDS times that radius (the voxel is that much coarser than needed).
    An iso-level above the slice's escape radius R is refused (the surface DE = level lies
    farther from the set than the set is wide: a rounded blob, not the set), one above
    BLOB_LEVEL * R is warned about."""
    R = scene.julia.slice_radius
    warnings = []
    r = R + level
    across = 2.0 * r / grid.h
    half = grid.n * grid.h / 2
    if across < MIN_VOXELS_ACROSS:
        raise repair.MeshError(
            f"mesh.bounds {half:.4g} makes a voxel of {grid.h:.4g} scene units, so the set (radius {r:.4g}) "
            f"spans {across:.2g} voxels and the mesh would be a few faces; use bounds \"auto\" or at most "
            f"{r * grid.n / MIN_VOXELS_ACROSS:.4g}, or raise the resolution")
    if level > R:
        raise repair.MeshError(
            f"mesh.level {level:.4g} is more than the set's radius {R:.4g}: the surface DE = level would be a "
            f"rounded blob around the set, not its shape; use \"auto\" or a level below {BLOB_LEVEL * R:.3g}")
    if level > BLOB_LEVEL * R:
        warnings.append(f"mesh.level {level:.4g} is {level / R:.2g} of the set's radius {R:.4g}: the surface "
                        f"rounds off every detail thinner than {2 * level:.3g}; \"auto\" is half a voxel")
    if half > WIDE_BOUNDS * r:
        warnings.append(f"mesh.bounds {half:.4g} is {half / r:.3g} times the set's radius {r:.4g}: the voxel "
                        f"({grid.h:.4g}) is that much coarser than with bounds \"auto\"")
    return warnings


# ----------------------------------------------------------------------------
# the stages: sample -> extract -> weld -> clean -> (thicken) -> simplify -> (flat base,
# scale, hollow) -> gate -> report, then MeshResult.save writes. Each stage takes the job and
# the previous stage's output and returns its own; :func:`mesh` drives them. A bricked job
# (qjulia.distributed.meshjob.bricked_solid) runs sample .. simplify brick by brick and
# hands the same Solid to the same later stages.

@dataclass(frozen=True)
class Goal:
    """The simplification asked for: simplify (False: keep the raw mesh), target_faces
    (faces; None: not asked), max_error (voxels), max_error_mm (mm at print.size_mm),
    engine ("qem" or "pymeshlab"; None: mesh.simplifier). The first that applies wins, then
    mesh.target_faces, mesh.max_error, print.tolerance_mm (:meth:`resolve`)."""
    simplify: bool = True
    target_faces: int | None = None
    max_error: float | None = None
    max_error_mm: float | None = None
    engine: str | None = None

    def resolve(self, scene: Scene, voxel: float, k_mm: float) -> tuple[int, float | None, bool]:
        """(face target (0: none), tolerance in mm (None: none), default: print.tolerance_mm
        applies) for a voxel (scene units) at k_mm mm per scene unit; (0, None, False) when
        simplify is False."""
        ms, pr = scene.mesh, scene.print
        if not self.simplify:
            return 0, None, False
        if self.target_faces is not None:
            return int(self.target_faces), None, False
        if self.max_error is not None:
            return 0, float(self.max_error) * voxel * k_mm, False
        if self.max_error_mm is not None:
            return 0, float(self.max_error_mm), False
        if ms.target_faces > 0:
            return int(ms.target_faces), None, False
        if ms.max_error > 0:
            return 0, ms.max_error * voxel * k_mm, False
        return 0, (pr.tolerance_mm if pr.tolerance_mm > 0 else None), True


@dataclass
class MeshJob:
    """What every stage of one mesh job reads: the scene, the grid, the iso-level (scene
    units), iterations, the auto-detail record (or None), the packed parameters P (float64),
    whether c is dust, the goal, the warnings so far (appended to), the reporter and the phase
    clock (phase: seconds by stage; lap(name) closes a stage, see qjulia.io.progress.phase_clock)."""
    scene: Scene
    grid: Grid
    level: float
    iterations: int
    auto: dict | None
    P: np.ndarray
    dust: bool
    goal: Goal
    warnings: list
    rep: Reporter
    phase: dict
    lap: Callable
    tic: float

    @property
    def n(self) -> int:
        return self.grid.n


def start(scene: Scene, *, resolution: int | None = None, goal: Goal = Goal(), iterations: int | None = None,
          progress: Reporter | None = None) -> MeshJob:
    """The job: grid (:func:`mesh_grid`), level, warnings and parameters (:func:`mesh_setup`,
    which raises repair.MeshError first when the voxel is too coarse)."""
    rep = reporter(progress)
    tic = time.perf_counter()
    phase, lap = phase_clock(tic)
    grid = mesh_grid(scene, int(resolution or scene.mesh.resolution))
    level, warnings, it, auto, P, dust = mesh_setup(scene, grid, iterations=iterations, rep=rep)
    lap("detail")
    return MeshJob(scene, grid, level, it, auto, P, dust, goal, warnings, rep, phase, lap, tic)


@dataclass
class Sampled:
    """The sample stage's output: the sparse field (qjulia.meshing.sampling.SparseField) or
    the dense grid values ((n+1)^3 float32), and stats (de_evals, active_blocks, ...)."""
    sparse: object | None
    dense: np.ndarray | None
    stats: dict


@dataclass
class Blocks:
    """The extract stage's output: marching cubes per block, not welded (verts (V, 3)
    float64 grid index units, faces (F, 3) int64, boundary (V,) bool), or the dense mesh
    (boundary None: its vertices are unique already); subs (S, 3) int64 the active
    sub-blocks (for the thickening; None: every one)."""
    verts: np.ndarray
    faces: np.ndarray
    boundary: np.ndarray | None
    subs: np.ndarray | None
    stats: dict


@dataclass
class RawMesh:
    """The weld stage's output: vertices (V, 3) float64 grid index units, faces (F, 3) int,
    subs and stats as :class:`Blocks`."""
    vertices: np.ndarray
    faces: np.ndarray
    subs: np.ndarray | None
    stats: dict


@dataclass
class Solid:
    """A closed mesh in scene units between clean and scale: vertices (V, 3) float64, faces
    (F, 3) int32 outward; components (the count the gate expects; None: not known); shell
    ({bodies, voids, genus_bodies} of the last clean; None: measured on the final mesh);
    volume (scene units^3, of the last clean); last (what the gate names on failure);
    k_mm (mm per scene unit at the raw mesh's scale); what cleaning measured
    (degenerate_removed, components_kept, components_dropped, voids_dropped, faces_raw);
    raw (vertices, faces) before simplification, scene units (None when not kept);
    the records: thicken, simplify (info), simplified, tolerance_mm, hausdorff_mm
    ([raw -> simplified, back] mm, the figure acceptance used, repair.simplify_to_error: the
    sampled maxima, or the certified bounds with mesh.certify_error; or None; extra gets
    "hausdorff_sampled_mm", the sampled maxima, and "hausdorff_method", "sampled" or
    "certified"), cut_scene (the flat base plane, scene units);
    sample (de_evals, active_blocks, dense), dust_note ((bodies, voids, kept): the dust
    warning still to say, with the final shells' genus) and extra (more stats keys)."""
    vertices: np.ndarray
    faces: np.ndarray
    components: int | None
    shell: dict | None
    volume: float
    last: str
    k_mm: float
    degenerate_removed: int
    components_kept: int
    components_dropped: int
    voids_dropped: int
    faces_raw: int
    sample: dict
    raw: tuple | None = None
    thicken: dict | None = None
    simplify: dict = field(default_factory=dict)
    simplified: bool = False
    tolerance_mm: float | None = None
    hausdorff_mm: list | None = None
    n_simplified: int = 0
    cut_scene: float | None = None
    dust_note: tuple | None = None
    extra: dict = field(default_factory=dict)


@dataclass
class Printed:
    """The mesh in millimetres (bed at z = 0): vertices (V, 3) float64, faces (F, 3) int32;
    scale (mm per scene unit) and offset (3,) mm: mm = scene * scale + offset; components,
    shell and last as :class:`Solid` (after hollowing), hollow: its record or None."""
    vertices: np.ndarray
    faces: np.ndarray
    scale: float
    offset: np.ndarray
    components: int | None
    shell: dict | None
    last: str
    hollow: dict | None = None


def sample(job: MeshJob, *, dense: bool = False) -> Sampled:
    """Sample the field: the dense grid (dense, or a grid under 48 cells, where the seed lines
    alone cost about as much), else the sparse flood from the seed lines."""
    grid, rep = job.grid, job.rep
    ms = job.scene.mesh
    if dense or job.n < 48:
        rep.phase("sample", total=1, unit="grid")
        vals = sample_dense(grid, job.P, job.level)
        out = Sampled(None, vals, {"de_evals": int(grid.dense_samples), "active_blocks": 0, "dense": True})
    else:
        sf = sample_sparse(grid, job.P, job.level, bs=ms.block, step_scale=0.25 if job.dust else 0.5,
                           progress=rep.phase("sample", unit="sub-block"))
        out = Sampled(sf, None, {**sf.stats, "dense": False})
    job.lap("sample")
    return out


def extract(job: MeshJob, s: Sampled, *, subs: bool = False) -> Blocks:
    """Marching cubes on the sampled field; subs: also list the active sub-blocks (the
    thickening needs them)."""
    rep = job.rep
    if s.dense is not None:
        rep.phase("extract", total=1, unit="grid")
        vi, fi = mesh_dense(s.dense)
        s.dense = None
        out = Blocks(vi, fi, None, None, s.stats)
    else:
        sf = s.sparse
        vb, fb, bd = march_blocks(sf.origins, sf.values, active=sf.active,
                                  progress=rep.phase("extract", total=len(sf.origins), unit="block"))
        out = Blocks(vb, fb, bd, _sub_blocks(sf.origins, sf.active, job.scene.mesh.block) if subs else None, s.stats)
        s.sparse = None
    job.lap("extract")
    return out


def weld(job: MeshJob, b: Blocks) -> RawMesh:
    """One vertex per grid edge (:func:`qjulia.meshing.extract.weld_blocks`); the dense
    mesh's vertices are unique already."""
    if b.boundary is None:
        out = RawMesh(b.verts, b.faces, b.subs, b.stats)
    else:
        vi, fi = weld_blocks(b.verts, b.faces, b.boundary, job.n)
        out = RawMesh(vi, fi, b.subs, b.stats)
    b.verts = b.faces = b.boundary = None
    job.lap("weld")
    return out


def no_surface(job: MeshJob, *, cap_only: bool) -> repair.MeshError:
    """The one-line error of a job that found no surface (cap_only: only the cap at the
    bounds, the level encloses the whole box)."""
    g = job.grid
    if cap_only:
        return repair.MeshError(f"no surface in bounds: level {job.level:.4g} encloses the whole box "
                                f"(half-size {g.n * g.h / 2:.4g}); only the cap at the bounds was found")
    return repair.MeshError(f"no surface in bounds (half-size {g.n * g.h / 2:.4g}, level {job.level:.4g}): "
                            "the field has one sign everywhere")


def clean(job: MeshJob, raw: RawMesh) -> Solid:
    """To scene units, the components kept (mesh.keep, mesh.min_component_faces), cavities
    filled unless print.keep_voids (:func:`repair.clean`), wound outward. Raises
    repair.MeshError when there is no surface."""
    grid, ms, pr = job.grid, job.scene.mesh, job.scene.print
    vi, fi = raw.vertices, raw.faces
    if fi.shape[0] == 0:
        raise no_surface(job, cap_only=False)
    if np.any((vi < 1.0) | (vi > grid.n - 1.0), axis=1).all():
        raise no_surface(job, cap_only=True)
    job.rep.phase("clean", total=fi.shape[0], unit="face")
    vi *= grid.h
    vi += grid.lo
    c = repair.clean(vi, fi, keep=ms.keep, min_faces=ms.min_component_faces, voids=pr.keep_voids)
    raw.vertices = raw.faces = None
    f = c.faces
    if job.dust:  # pieces are the outer shells (positive volume); cavities inside them are not pieces
        job.warnings.append(dust_warning(c.bodies, c.voids, c.kept, c.genus_bodies, job.level, grid.h))
    volume = c.volume
    if volume < 0:   # marching cubes winds outward; a negative volume means it did not
        f = np.ascontiguousarray(f[:, ::-1])
        volume = -volume
    v = c.vertices
    lo, hi = bounds(v)
    k_mm = pr.size_mm / float((hi - lo).max())   # mm per scene unit, raw scale
    st = raw.stats
    out = Solid(v, f, c.kept, {"bodies": len(c.genus_bodies), "voids": len(c.genus_voids),
                               "genus_bodies": c.genus_bodies}, volume, "the marching-cubes mesh", k_mm,
                c.degenerate_removed, c.kept, c.dropped, c.voids_dropped, int(f.shape[0]),
                {"de_evals": int(st["de_evals"]), "active_blocks": int(st.get("active_blocks", 0)),
                 "dense": bool(st.get("dense", False))})
    out.extra["_subs"] = raw.subs
    job.lap("clean")
    return out


def thicken(job: MeshJob, s: Solid) -> Solid:
    """Thicken the parts thinner than print.min_thickness_mm, only those (:func:`_thicken`),
    then clean again; a no-op when print.min_thickness_mm is 0."""
    subs = s.extra.pop("_subs", None)
    pr, ms, grid = job.scene.print, job.scene.mesh, job.grid
    if pr.min_thickness_mm <= 0:
        return s
    job.rep.phase("thicken", total=s.faces.shape[0], unit="face")
    limit = thicken_limit(pr.min_thickness_mm, pr.size_mm, s.k_mm)
    if subs is None:
        ar = np.arange(2 * -(-job.n // ms.block))
        subs = np.stack(np.meshgrid(ar, ar, ar, indexing="ij"), -1).reshape(-1, 3)
    vt, ft, tinfo = _thicken(grid, job.P, job.level, ms.block, subs, s.vertices, s.faces, limit)
    del subs
    k_mm = s.k_mm
    if tinfo["core_points"]:
        ct = repair.clean(vt, ft, keep=ms.keep, min_faces=ms.min_component_faces, voids=pr.keep_voids)
        del vt, ft
        tinfo.update(volume_before=s.volume, volume_after=ct.volume, genus_before=int(sum(s.shell["genus_bodies"])),
                     genus_after=int(sum(ct.genus_bodies)))
        tinfo["volume_added"] = (ct.volume - s.volume) / s.volume
        s.vertices, s.faces, s.volume, s.components = ct.vertices, ct.faces, ct.volume, ct.kept
        s.voids_dropped += ct.voids_dropped
        s.shell = {"bodies": len(ct.genus_bodies), "voids": len(ct.genus_voids), "genus_bodies": ct.genus_bodies}
        s.k_mm = k_mm = pr.size_mm / float((s.vertices.max(axis=0) - s.vertices.min(axis=0)).max())
        s.last = "the thickened mesh"
    tinfo = {"limit_mm": pr.min_thickness_mm, "thickened": bool(tinfo["core_points"]),
             **{k: (x * k_mm if k == "radius" else x) for k, x in tinfo.items()}}
    tinfo["radius_mm"] = tinfo.pop("radius")
    s.thicken = tinfo
    job.lap("thicken")
    return s


def simplify_solid(job: MeshJob, s: Solid) -> Solid:
    """Simplify to the goal (:class:`Goal`): a face target (repair.simplify_faces) or an
    error bound measured both ways (repair.simplify_to_error), in millimetres at the raw
    scale; the result is kept only when it passes repair.check_mesh (else a warning and the
    unsimplified mesh). s.raw keeps the mesh before it."""
    s.extra.pop("_subs", None)
    scene, grid = job.scene, job.grid
    tf, tol_mm, default_tol = job.goal.resolve(scene, grid.h, s.k_mm)
    engine = scene.mesh.simplifier if job.goal.engine is None else str(job.goal.engine)
    s.raw = (s.vertices, s.faces)
    s.tolerance_mm = tol_mm
    k_mm = s.k_mm
    if tf > 0 or tol_mm is not None:
        job.rep.phase("simplify", total=s.faces.shape[0], unit="face")
        v, f = s.vertices, s.faces
        # the simplifiers run in millimetres (pymeshlab's collapse is not scale-free; its
        # error model was measured there)
        try:
            if tf > 0:
                vs, fs = repair.simplify_faces(v * k_mm, f, tf, engine=engine)
                sinfo = {"engine": engine, "target_faces": int(tf)}
            else:
                certify = bool(scene.mesh.certify_error)
                vs, fs, sinfo = repair.simplify_to_error(v * k_mm, f, tol_mm, voxel=grid.h * k_mm, engine=engine,
                                                         skip_above=repair.MIN_GAIN if default_tol else 1.0,
                                                         certify=certify)
                sinfo["max_error_mm"] = tol_mm
                sinfo["hausdorff_method"] = "certified" if certify else "sampled"
                sinfo["hausdorff_sampled_mm"] = sinfo.pop("hausdorff")
                sinfo["hausdorff_mm"] = sinfo.pop("hausdorff_bound") if certify else sinfo["hausdorff_sampled_mm"]
            s.simplify = sinfo
            if tf > 0 or sinfo["simplified"]:
                chk = sinfo.pop("check", None) or repair.check_mesh(vs, fs, components=s.components)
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


def flat_base(job: MeshJob, s: Solid) -> Solid:
    """print.flat_base: the flat base cut (:func:`cut_flat_base`), in scene units before the
    scale, so the longest side stays print.size_mm; a no-op without it."""
    if not job.scene.print.flat_base:
        return s
    cb = cut_flat_base(s.vertices, s.faces, job.level)
    s.vertices, s.faces, s.components, s.last = cb.vertices, cb.faces, cb.kept, "the flat-based mesh"
    s.cut_scene = float(s.vertices[:, 2].min())
    s.shell = {"bodies": len(cb.genus_bodies), "voids": len(cb.genus_voids), "genus_bodies": cb.genus_bodies}
    job.lap("base")
    return s


def scale(job: MeshJob, s: Solid) -> Printed:
    """To millimetres (:func:`to_print_mm`): the longest side print.size_mm, bed at z = 0."""
    vm, k, offset = to_print_mm(s.vertices, job.scene.print.size_mm)
    return Printed(vm, s.faces, k, offset, s.components, s.shell, s.last)


def hollow(job: MeshJob, p: Printed) -> Printed:
    """print.hollow_mm: hollow the thick cores with drain holes (:func:`printprep.hollow`),
    warnings for the cavities left solid; a no-op without it."""
    pr = job.scene.print
    if pr.hollow_mm <= 0:
        return p
    warnings = job.warnings
    vh, fh, hinfo = printprep.hollow(p.vertices, p.faces, pr.hollow_mm, drain=pr.drain_mm)
    narrow = hinfo["too_narrow"]
    fits = (f"no {pr.drain_mm:g} mm drain hole fits {'it' if narrow == 1 else 'them'} (the cavity is narrower "
            "than the drill, or the drill would run along the outer surface on its way out)")
    if hinfo["cavities"]:
        p.vertices, p.faces, p.components, p.last = vh, fh.astype(np.int32), None, "the hollowed mesh"
        p.shell = repair.shells(p.vertices, p.faces)
        if narrow:
            warnings.append(f"hollow: {narrow} cavit{'y' if narrow == 1 else 'ies'} left solid: {fits}")
        if hinfo["drain_above_floor_mm"] > pr.hollow_mm:
            warnings.append(f"hollow: a drain hole opens {hinfo['drain_above_floor_mm']:.1f} mm above the lowest "
                            "point of its cavity (no clean way down under that): drain the print turned over")
    elif narrow:
        warnings.append(f"hollow: {narrow} cavit{'y' if narrow == 1 else 'ies'} but {fits}; the print stays solid")
    else:
        warnings.append(f"hollow: no core is thicker than twice the {pr.hollow_mm:g} mm wall; "
                        "the print stays solid")
    p.hollow = hinfo
    job.lap("hollow")
    return p


def gate(job: MeshJob, p: Printed, manifold: bool | None = None) -> tuple[np.ndarray, repair.MeshCheck, dict]:
    """The export gate (:func:`repair.export_gate`) on the float32 vertices that are written:
    raises repair.MeshError unless the predicate (and with mesh.manifold_gate, or manifold,
    manifold3d) accepts; p.shell measured (:func:`repair.shells`) where no stage kept it.
    Returns (the float32 vertices (V, 3), the check, the gate record)."""
    job.rep.phase("check", total=p.faces.shape[0], unit="face")
    v32 = p.vertices.astype(np.float32)
    p.faces = np.ascontiguousarray(p.faces, np.int32)
    check, g = repair.export_gate(v32, p.faces, components=p.components, what=p.last,
                                  manifold=job.scene.mesh.manifold_gate if manifold is None else bool(manifold))
    if p.shell is None:   # the shells, where no stage kept them (the bricks, simplification): measured here
        p.shell = repair.shells(p.vertices, p.faces)
    job.lap("check")
    return v32, check, g


def report(job: MeshJob, s: Solid, p: Printed, colors) -> tuple[dict, dict, np.ndarray | None, np.ndarray | None]:
    """The reports on the final millimetre mesh (:func:`print_reports`: wall thickness, bed
    contact), the dust note still to say (with the shells :func:`gate` has), and
    the vertex colours. Returns (thickness report, bed contact, (V,) thickness mm of every
    vertex or None, colours (V, 4) uint8 or None)."""
    rep, pr = job.rep, job.scene.print
    rep.phase("report", total=p.vertices.shape[0], unit="vertex")
    thickness, contact, t_all = print_reports(p.vertices, p.faces, pr, every=colors == "thickness",
                                              warnings=job.warnings)
    if s.dust_note is not None:
        job.warnings.append(dust_warning(*s.dust_note, p.shell["genus_bodies"], job.level, job.grid.h))
    job.lap("report")
    col = None
    if colors:
        rep.phase("colors", total=p.vertices.shape[0], unit="vertex")
        col = mesh_colors(job.scene, p.vertices, p.scale, p.offset, job.P, colors, t_all)
        job.lap("colors")
    return thickness, contact, t_all, col


def result(job: MeshJob, s: Solid, p: Printed, v32: np.ndarray, check: repair.MeshCheck, g: dict,
           reports: tuple) -> MeshResult:
    """The MeshResult and its stats (see :func:`mesh`); the warnings logged once."""
    thickness, contact, t_all, col = reports
    grid, pr, ph = job.grid, job.scene.print, job.phase
    sh, vm = p.shell, p.vertices
    stats = {
        "elapsed_s": time.perf_counter() - job.tic,
        "sample_mesh_s": sum(ph.get(k, 0.0) for k in ("sample", "extract", "weld", "seed", "brick")),
        "phase_s": ph,
        "resolution": job.n,
        "iterations": job.iterations,
        "level": job.level,
        "voxel": grid.h,
        "bounds_half": grid.n * grid.h / 2,
        "de_evals": int(s.sample["de_evals"]),
        "dense_evals": int(grid.dense_samples),
        "eval_fraction": s.sample["de_evals"] / grid.dense_samples,
        "active_blocks": int(s.sample.get("active_blocks", 0)),
        "dense": bool(s.sample.get("dense", False)),
        "faces_raw": int(s.faces_raw),
        "faces": int(p.faces.shape[0]),
        "vertices": int(vm.shape[0]),
        "degenerate_removed": s.degenerate_removed,
        "components_kept": s.components_kept,
        "components_dropped": s.components_dropped,
        "components": check.components,
        "bodies": sh["bodies"],
        "voids": sh["voids"],
        "voids_dropped": s.voids_dropped,
        "genus_bodies": sh["genus_bodies"][:100],
        "simplified": s.simplified,
        "simplify": s.simplify,
        "tolerance_mm": s.tolerance_mm,
        "watertight": check.watertight,
        "winding_consistent": check.winding_consistent,
        "gate": g["gate"],
        "manifold_status": g["manifold_status"],
        "genus": int(sum(sh["genus_bodies"])),
        "volume": check.volume,
        "area": check.area,
        "bbox": [[float(x) for x in b] for b in bounds(vm)],
        "volume_scene": check.volume / p.scale ** 3,
        "size_mm": pr.size_mm,
        "scale_mm_per_unit": p.scale,
        "offset_mm": [float(x) for x in p.offset],
        "cut_plane": None if s.cut_scene is None else {"z_mm": 0.0, "z_scene": s.cut_scene},
        "thickness": thickness,
        "thicken": s.thicken,
        "hollow": p.hollow,
        "bed_contact": contact,
        "dust": job.dust,
        "peak_rss_mb": _peak_rss_mb(),
        **s.extra,
    }
    if s.simplified and s.hausdorff_mm is not None:
        stats["hausdorff_mm"] = [float(x) for x in s.hausdorff_mm]
        stats.setdefault("hausdorff_method", "sampled")   # (the bricked path measures at samples)
        stats.setdefault("hausdorff_sampled_mm", stats["hausdorff_mm"])
    if job.auto is not None:
        stats["iterations_auto"] = job.auto
    job.rep.end()
    for w in job.warnings:   # returned in MeshResult.warnings and logged once (the CLI shows the log)
        log.warning(w)
    raw_v, raw_f = s.raw if s.raw is not None else (None, None)
    res = MeshResult(vm, p.faces, col, p.scale, p.offset, job.level, grid.h, stats, job.warnings, raw_v, raw_f, v32,
                     scene=job.scene)
    res.thickness = t_all
    return res


def mesh(scene: Scene, *, resolution: int | None = None, dense: bool = False,
         target_faces: int | None = None, max_error: float | None = None, max_error_mm: float | None = None,
         simplify: bool = True, simplifier: str | None = None, manifold_gate: bool | None = None,
         colors: bool | str = False, progress: Reporter | None = None,
         iterations: int | None = None, bricks=None) -> MeshResult:
    """Mesh the iso-surface DE = level of the scene's Julia set as a print.

    Order (the stage functions of this module): sample, extract (marching cubes), weld,
    clean (cavities dropped unless print.keep_voids), thicken the parts thinner than
    print.min_thickness_mm (only those), simplify, flat base cut (print.flat_base, in
    scene units), scale to print.size_mm (after the cut, so the longest side is the size
    asked for), hollow (print.hollow_mm), the gate, then the reports: wall thickness
    (stats["thickness"], :func:`printprep.thickness_report`), bed contact
    (stats["bed_contact"]) and shells (stats["bodies"], ["voids"], ["genus_bodies"];
    stats["genus"] is the bodies' total, cavities apart; stats["voids_dropped"] the
    cavities filled). bricks: a :class:`qjulia.distributed.meshjob.Bricks` (engine, brick
    edge, cache): sample .. simplify run brick by brick (its ``solid(job)``, which returns
    the :class:`Solid` the later stages here take); what needs the whole mesh is refused
    first (its ``refuse(scene, goal, dense=...)`` raises meshjob.BrickError).

    Simplification goal, first that applies: target_faces, max_error (voxels) or
    max_error_mm (mm at print.size_mm), mesh.target_faces, mesh.max_error, and by
    default print.tolerance_mm (the error bounds are measured, both ways, see
    :func:`repair.simplify_to_error`); simplify=False keeps the raw mesh. simplifier:
    "qem" or "pymeshlab" (default mesh.simplifier; see repair.SIMPLIFIERS). colors: False,
    True / "trap", "iterations" (the render palette) or "thickness"
    (:func:`printprep.thickness_colors`). The export gate is :func:`repair.export_gate` on
    the float32 vertices that are written: the linear predicate (which implies manifold3d's
    NoError), and manifold3d as a second gate when manifold_gate (default
    mesh.manifold_gate); stats["gate"] says which ran.
    Raises repair.MeshError when there is no surface in the bounds or no valid mesh can be
    made (naming the last step), or (before any work) when the voxel is too coarse for the
    set (see :func:`check_grid`). progress: phases (detail), sample, extract, clean,
    (thicken), (simplify), check, report, (colors) (qjulia.io.progress).

    stats["phase_s"]: seconds per phase (detail: the iterations probe; sample,
    extract (marching cubes), weld, clean, thicken, simplify (with its error
    measurement), base, hollow, check (the export gate), report (thickness, bed contact,
    shells), colors; save adds write), none of them counting numba compilation: that is
    phase_s["compile"] (a first run's; 0 once numba has the kernels cached).
    """
    goal = Goal(simplify, target_faces, max_error, max_error_mm, simplifier)
    if bricks is not None:   # (no import of the distributed layer: bricks brings its stages)
        bricks.refuse(scene, goal, dense=dense)
    job = start(scene, resolution=resolution, goal=goal, iterations=iterations, progress=progress)
    if bricks is not None:
        s = bricks.solid(job)
    else:
        raw = weld(job, extract(job, sample(job, dense=dense), subs=scene.print.min_thickness_mm > 0))
        s = simplify_solid(job, thicken(job, clean(job, raw)))
    p = hollow(job, scale(job, flat_base(job, s)))
    v32, check, g = gate(job, p, manifold_gate)
    return result(job, s, p, v32, check, g, report(job, s, p, colors))


def print_reports(vm: np.ndarray, f: np.ndarray, pr, *, every: bool = False,
                  warnings: list | None = None) -> tuple[dict, dict, np.ndarray | None]:
    """The reports on a final millimetre mesh vm (V, 3) float64, f (F, 3) int32 outward:
    (wall thickness report (:func:`printprep.thickness_survey`: exact under its
    exact_below_mm, the minimum and the thin shares always, a figure over it sampled within
    its range_mm; with min_at_mm, the thinnest chord's vertex (3,) mm, for its index), bed contact (:func:`printprep.bed_contact`), the (V,) thickness mm of
    every vertex when every chord was measured in full (every=True, or a small mesh) else
    None). pr: the scene's
    PrintSettings. A bed contact under
    MIN_CONTACT_SHARE of the footprint (without a flat base) appends a warning to warnings."""
    limit_mm = pr.min_thickness_mm if pr.min_thickness_mm > 0 else None
    thickness, t = printprep.thickness_survey(vm, f, limit=limit_mm, exact=every)
    t_all = t if thickness["method"] == "exact" else None
    at = thickness.pop("min_at")
    thickness["min_at_mm"] = None if at is None else [float(x) for x in vm[at]]
    contact = printprep.bed_contact(vm, f)
    if (warnings is not None and contact["area_mm2"] < MIN_CONTACT_SHARE * contact["footprint_mm2"]
            and not pr.flat_base):
        warnings.append(f"the print touches the bed on {contact['area_mm2']:.1f} mm^2 "
                        f"({contact['islands']} island{'s' if contact['islands'] != 1 else ''}): "
                        "it may tip or come loose; --flat-base cuts a flat bottom")
    return thickness, contact, t_all


def mesh_colors(scene: Scene, vm: np.ndarray, scale: float, offset: np.ndarray, P: np.ndarray, colors,
                thickness: np.ndarray | None) -> np.ndarray:
    """(V, 4) uint8 vertex colours of the final mesh vm (V, 3) mm: colors "thickness" from
    the (V,) wall thickness mm (:func:`printprep.thickness_colors`, red under
    print.min_thickness_mm, else 0.4 mm), True / "trap" / "iterations" the render palette at
    the vertices mapped back to scene units (mm = scene * scale + offset)."""
    pr = scene.print
    if colors == "thickness":
        return printprep.thickness_colors(thickness, (pr.min_thickness_mm if pr.min_thickness_mm > 0 else None)
                                          or printprep.THICKNESS_LIMITS_MM["fdm_0.4"])
    return vertex_colors(scene, (vm - offset) / scale, P, "trap" if colors is True else str(colors))

def vertex_colors(scene: Scene, v_scene: np.ndarray, P: np.ndarray, by: str = "trap") -> np.ndarray:
    """RGBA uint8 (V, 4) from the render palette at the vertices (scene units), by the
    orbit trap (min |q| / R(c)) or by the iteration count to escape (n / max iterations)."""
    _, n, trap = point_values(v_scene, P)
    return orbit_colors(n, trap, by=by, escape_radius=scene.julia.escape_radius, max_iterations=int(P[20]))
