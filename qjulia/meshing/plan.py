"""The plan of a mesh job's grid: the sample grid around the set (:func:`mesh_grid`), the
iso-level (:func:`mesh_level`), the checks that refuse a grid before any sampling
(:func:`check_grid`), and what every job fixes before sampling (:func:`mesh_setup`:
iterations, packed parameters, dust). Shared by the mesh job's plan stage
(:func:`qjulia.meshing.stages.job.start`), the bricked job and the CLI's checks.
"""
from __future__ import annotations

import numpy as np

from ..fractal.classify import is_dust
from ..fractal.params import pack_julia
from ..io.progress import Reporter
from ..march.detail import resolve_iterations
from ..scene import Scene
from . import repair
from .sampling import Grid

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
