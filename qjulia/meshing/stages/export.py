"""The export stage: :class:`MeshResult` (the job's product) and its ``save`` (the mesh file,
its JSON sidecar and the stats as one output set), the sidecar's contents and its check."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...io.files import InputError, OutputSet, Stream, check_file_record, check_outputs, read_json
from ...io.progress import Reporter, compile_tally, reporter
from ...scene import Scene
from ..export import MESH_FORMATS, mesh_stream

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

    from ..._version import __version__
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
