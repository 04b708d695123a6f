"""The simplify stage: to the job's goal (a face target or an error bound measured both ways),
in millimetres at the raw scale, kept only when the result passes the mesh check."""
from __future__ import annotations

from .. import repair
from .job import MeshJob
from .types import Solid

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
