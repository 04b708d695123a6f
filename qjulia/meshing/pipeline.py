"""The mesh job's driver: Scene -> plan -> sample -> extract -> weld -> clean -> (thicken)
-> simplify -> (flat base) -> scale to millimetres -> (hollow) -> export gate (the linear
predicate; manifold3d opt-in) -> report -> result, each stage a module of
:mod:`qjulia.meshing.stages` (their typed inputs and outputs in
:mod:`qjulia.meshing.stages.types`); :func:`mesh` calls them in that order. The surface
stages sample .. simplify are one brick's (:func:`qjulia.meshing.stages.brick.one_brick`,
the whole grid in this process) or a bricked job's (:class:`qjulia.distributed.meshjob.Bricks`,
whose one-brick plan runs the same one_brick); both hand a Solid to the same later stages.

Output vertices are in millimetres, scaled so the longest side is
``print.size_mm``, centred on x/y with the lowest point at z = 0 (the print
bed). ``MeshResult.to_scene`` maps them back to scene units.

The names the stage modules define are re-exported here (the import paths callers use).
"""
from __future__ import annotations

from ..io.progress import Reporter
from ..scene import Scene
from .plan import BLOB_LEVEL, MIN_VOXELS_ACROSS, WIDE_BOUNDS, check_grid, mesh_grid, mesh_level, mesh_setup
from .stages.base import cut_flat_base, flat_base
from .stages.brick import one_brick
from .stages.clean import clean, no_surface
from .stages.colors import mesh_colors, vertex_colors
from .stages.export import MeshResult, output_paths, read_sidecar, sidecar
from .stages.extract import extract
from .stages.gate import gate
from .stages.hollow import hollow
from .stages.job import MeshJob, start
from .stages.report import MIN_CONTACT_SHARE, print_reports, report
from .stages.result import result
from .stages.sample import sample
from .stages.scale import scale, to_print_mm
from .stages.simplify import simplify_solid
from .stages.thicken import thicken
from .stages.types import Blocks, Goal, Printed, RawMesh, Sampled, Solid, dust_warning
from .stages.weld import weld
from .thickening import (THICKEN_BLEND_VOX, THICKEN_MARGIN_VOX, field_on_subs, thicken_limit, thicken_radius,
                         thicken_reach, thickened_blocks)

__all__ = ["MeshResult", "mesh", "one_brick", "Goal", "MeshJob", "Solid", "Printed", "start", "sample", "extract",
           "weld", "clean", "thicken", "simplify_solid", "flat_base", "scale", "hollow", "gate", "report", "result",
           "mesh_grid", "mesh_level", "sidecar", "output_paths", "read_sidecar", "check_grid",
           "print_reports", "vertex_colors", "mesh_setup", "cut_flat_base", "to_print_mm",
           "mesh_colors", "no_surface", "dust_warning", "Sampled", "Blocks", "RawMesh", "thicken_limit",
           "thicken_radius", "thicken_reach", "thickened_blocks", "field_on_subs", "THICKEN_BLEND_VOX",
           "THICKEN_MARGIN_VOX", "MIN_CONTACT_SHARE", "MIN_VOXELS_ACROSS", "WIDE_BOUNDS", "BLOB_LEVEL"]


def mesh(scene: Scene, *, resolution: int | None = None, dense: bool = False,
         target_faces: int | None = None, max_error: float | None = None, max_error_mm: float | None = None,
         simplify: bool = True, simplifier: str | None = None, manifold_gate: bool | None = None,
         colors: bool | str = False, progress: Reporter | None = None,
         iterations: int | None = None, bricks=None) -> MeshResult:
    """Mesh the iso-surface DE = level of the scene's Julia set as a print.

    Order (the stage modules of :mod:`qjulia.meshing.stages`): sample, extract (marching cubes), weld,
    clean (cavities dropped unless print.keep_voids), thicken the parts thinner than
    print.min_thickness_mm (only those), simplify, flat base cut (print.flat_base, in
    scene units), scale to print.size_mm (after the cut, so the longest side is the size
    asked for), hollow (print.hollow_mm), the gate, then the reports: wall thickness
    (stats["thickness"], :func:`printprep.thickness_report`), bed contact
    (stats["bed_contact"]) and shells (stats["bodies"], ["voids"], ["genus_bodies"];
    stats["genus"] is the bodies' total, cavities apart; stats["voids_dropped"] the
    cavities filled). bricks: a :class:`qjulia.distributed.meshjob.Bricks` (engine, brick
    edge, cache): sample .. simplify run by its ``solid(job, dense=dense)``, which returns
    the :class:`Solid` the later stages here take: a plan of one brick runs them as here, in
    this process, a plan of several brick by brick; what several bricks cannot do (dense,
    thickening with mesh.keep "largest") is refused first (its
    ``refuse(scene, goal, dense=..., resolution=...)`` raises meshjob.BrickError).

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
        bricks.refuse(scene, goal, dense=dense, resolution=resolution)
    job = start(scene, resolution=resolution, goal=goal, iterations=iterations, progress=progress)
    if bricks is not None:
        s = bricks.solid(job, dense=dense)   # (one brick: the same one_brick)
    else:
        s = one_brick(job, dense=dense)   # the in-process job: one brick, the whole grid
    s = flat_base(job, s)
    p = scale(job, s)
    p = hollow(job, p)
    v32, check, g = gate(job, p, manifold_gate)
    reports = report(job, s, p, colors)
    return result(job, s, p, v32, check, g, reports)
