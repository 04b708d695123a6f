"""Export for print: the mesh job of ``qjulia mesh`` (:func:`qjulia.meshing.pipeline.mesh`)
run in a background thread for the page, with its progress phases kept for the page to
poll, then the files (STL, 3MF, GLB, each with its sidecar, through
:meth:`MeshResult.save`), a preview of the mesh in its wall-thickness colours
(:func:`qjulia.validate.preview.render_preview`), a quick validation against the tracer
(:func:`qjulia.validate.report.validate_mesh`) with the mesh-vs-march silhouette overlay
of the scene view (:func:`qjulia.validate.metrics.diff_image`), and the print report.

A job belongs to the server, not to a connection: a page that goes away leaves it to
finish (or to be cancelled through :meth:`ExportJob.cancel`).
"""
from __future__ import annotations

import logging
import secrets
import threading
import time
from pathlib import Path

from ..io.progress import Reporter
from ..scene import Scene

__all__ = ["ExportJob", "Cancelled", "EXPORT_FORMATS", "VALIDATE_VIEWS", "VALIDATE_SIZE", "PREVIEW_SIZE"]

log = logging.getLogger(__name__)

#: the files an export writes, in this order
EXPORT_FORMATS = (".stl", ".3mf", ".glb")
#: the quick validation: orbit views besides the scene's, and their size (the CLI's
#: ``qjulia validate`` defaults are 14 views at 512 x 512)
VALIDATE_VIEWS = 4
VALIDATE_SIZE = (192, 192)
#: the preview and overlay images, pixels
PREVIEW_SIZE = (384, 384)
#: the wall the thickness colours are drawn against when the export sets no minimum (mm):
#: an FDM printer's 0.4 mm nozzle (qjulia.meshing.printprep.THICKNESS_LIMITS_MM)
DEFAULT_WALL_MM = 0.4


class Cancelled(Exception):
    """The job was cancelled."""


class _JobReporter(Reporter):
    def __init__(self, job: "ExportJob"):
        super().__init__()
        self.job = job

    def on_start(self, ph) -> None:
        self._show(ph)

    def on_update(self, ph) -> None:
        self._show(ph)

    def _show(self, ph) -> None:
        if self.job._cancel.is_set():
            raise Cancelled()
        self.job.phase, self.job.done, self.job.total = ph.name, ph.done, ph.total


def _report(stats: dict, warnings: list) -> dict:
    """The figures of the print report the page shows (a subset of the mesh's stats)."""
    lo, hi = stats["bbox"]
    t = stats["thickness"]
    keep = ("faces", "faces_raw", "vertices", "bodies", "genus", "voids", "voids_dropped", "volume", "area",
            "resolution", "iterations", "simplified", "watertight", "size_mm", "tolerance_mm", "dust")
    out = {k: stats.get(k) for k in keep}
    out["size_xyz_mm"] = [b - a for a, b in zip(lo, hi)]
    out["thickness"] = {k: t.get(k) for k in ("min_mm", "p1_mm", "p5_mm", "median_mm", "below_mm", "limit_mm",
                                             "below_limit") if k in t}
    out["bed_contact"] = stats.get("bed_contact")
    out["flat_base"] = stats.get("cut_plane") is not None
    out["hollow"] = stats.get("hollow")
    out["thicken"] = stats.get("thicken")
    out["elapsed_s"] = stats.get("elapsed_s")
    b = stats.get("bricks")   # a job meshed in bricks on an engine
    out["bricks"] = None if b is None else {k: b.get(k) for k in ("brick", "bricks_per_axis", "brick_tasks",
                                                                    "rounds", "engine")}
    out["warnings"] = list(warnings)
    return out


class ExportJob:
    """One export: scene (print and mesh settings applied) meshed into folder/name.EXT, in
    bricks on engine when one is given (a qjulia.distributed engine), else in this process.

    state: "running", "done", "failed" or "cancelled"; phase, done, total: the running phase
    of the mesh job and its units; error: the one-line reason of a failure; result (when
    done): {"files": {ext: name in folder}, "preview", "overlay": image names or None,
    "report": the print report, "validation": the verdict (or {"error": ...})}."""

    def __init__(self, scene: Scene, folder: Path, name: str, *, validate: bool = True, engine=None):
        self.id = secrets.token_hex(8)
        self.scene, self.folder, self.name, self.validate = scene, Path(folder), name, validate
        self.engine = engine
        self.state, self.phase, self.done, self.total = "running", "start", 0, None
        self.error: str | None = None
        self.result: dict | None = None
        self.started = time.time()
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"qjulia-export-{self.id}", daemon=True)

    def start(self) -> "ExportJob":
        self._thread.start()
        return self

    def cancel(self) -> None:
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def status(self) -> dict:
        return {"id": self.id, "state": self.state, "phase": self.phase, "done": self.done, "total": self.total,
                "error": self.error, "result": self.result, "elapsed_s": time.time() - self.started}

    def _run(self) -> None:
        try:
            self.result = self._work()
            self.state = "done"
        except Cancelled:
            self.state, self.error = "cancelled", "cancelled"
        except Exception as e:   # the job's failure is the page's message; the server goes on
            from ..io.files import OutputError
            from ..meshing.repair import MeshError
            self.state = "failed"
            self.error = str(e).splitlines()[0] if isinstance(e, (MeshError, OutputError, ValueError)) and str(e) \
                else f"{type(e).__name__}: {e}"
            if not isinstance(e, (MeshError, OutputError, ValueError)):
                log.warning("export %s failed: %s: %s", self.id, type(e).__name__, e)

    def _work(self) -> dict:
        from ..meshing.pipeline import mesh
        from ..io.files import write_atomic
        from ..rendering.image import encode_png
        rep = _JobReporter(self)
        pr = self.scene.print
        if self.engine is not None and pr.min_thickness_mm == 0 and pr.hollow_mm == 0:
            from ..distributed.meshjob import mesh_bricked   # as qjulia mesh --workers / --scheduler
            res = mesh_bricked(self.scene, engine=self.engine, progress=rep)
        else:   # (thickening and hollowing work on the whole mesh in one process, as in the CLI)
            res = mesh(self.scene, progress=rep)
        self.folder.mkdir(parents=True, exist_ok=True)
        files = {}
        for ext in EXPORT_FORMATS:
            rep.phase(f"write {ext[1:]}", total=1, unit="file")
            path = self.folder / f"{self.name}{ext}"
            res.save(path)
            files[ext[1:]] = path.name
        out = {"files": files, "report": _report(res.stats, res.warnings), "preview": None, "overlay": None,
               "validation": None}
        v_scene = res.to_scene(res.vertices)
        from ..march.framing import frame_scene
        from ..validate.raster import ValidationSetupError
        it = res.stats["iterations"]
        framed, _ = frame_scene(self.scene, *PREVIEW_SIZE, iterations=it)
        rep.phase("preview", total=1, unit="image")
        try:
            from ..meshing.printprep import thickness_colors
            from ..validate.preview import render_preview
            limit = self.scene.print.min_thickness_mm or DEFAULT_WALL_MM
            col = thickness_colors(res.thickness, limit) if res.thickness is not None else None
            img = render_preview(framed, v_scene, res.faces, col, size=PREVIEW_SIZE)
            write_atomic(self.folder / f"{self.name}-preview.png", encode_png(img))
            out["preview"] = f"{self.name}-preview.png"
            out["preview_wall_mm"] = limit
        except ValidationSetupError as e:
            out["preview_error"] = str(e)
        if self.validate:
            rep.phase("validate", total=1, unit="check")
            try:
                from ..validate.metrics import diff_image
                from ..validate.report import validate_mesh
                vs, _ = frame_scene(self.scene, *VALIDATE_SIZE, iterations=it)
                cut = res.stats["cut_plane"]
                vrep, images = validate_mesh(vs, v_scene, res.faces, level=res.level, voxel=res.voxel, iterations=it,
                                             views=VALIDATE_VIEWS, size=VALIDATE_SIZE, keep_images=True,
                                             raw_vertices=res.raw_vertices if res.stats["simplified"] else None,
                                             cut_z=cut["z_scene"] if cut else None)
                out["validation"] = {**vrep.summary, "views": len(vrep.views), "size": list(VALIDATE_SIZE)}
                hits, mask = images["scene"]
                write_atomic(self.folder / f"{self.name}-overlay.png", encode_png(diff_image(hits, mask)))
                out["overlay"] = f"{self.name}-overlay.png"
            except ValidationSetupError as e:
                out["validation"] = {"error": str(e)}
        rep.end()
        return out
