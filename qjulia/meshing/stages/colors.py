"""The colours stage (--colors): vertex colours of the final mesh, by the render palette or
the wall thickness."""
from __future__ import annotations

import numpy as np

from ...march.palette import orbit_colors
from ...march.tracer import point_values
from ...scene import Scene
from .. import printprep


def mesh_colors(scene: Scene, vm: np.ndarray, scale: float, offset: np.ndarray, P: np.ndarray, colors,
                thickness: np.ndarray | None) -> np.ndarray:
    """(V, 4) uint8 vertex colours of the final mesh vm (V, 3) mm: colors "thickness" from
    the (V,) wall thickness mm (:func:`printprep.thickness_colors`, red under
    print.min_thickness_mm, else 0.4 mm), True / "trap" / "iterations" the render palette at
    the vertices mapped back to scene units (mm = scene * scale + offset)."""
    if colors != "thickness":
        return vertex_colors(scene, (vm - offset) / scale, P, "trap" if colors is True else str(colors))
    pr = scene.print
    return printprep.thickness_colors(thickness, (pr.min_thickness_mm if pr.min_thickness_mm > 0 else None)
                                      or printprep.THICKNESS_LIMITS_MM["fdm_0.4"])


def vertex_colors(scene: Scene, v_scene: np.ndarray, P: np.ndarray, by: str = "trap") -> np.ndarray:
    """RGBA uint8 (V, 4) from the render palette at the vertices (scene units), by the
    orbit trap (min |q| / R(c)) or by the iteration count to escape (n / max iterations)."""
    _, n, trap = point_values(v_scene, P)
    return orbit_colors(n, trap, by=by, escape_radius=scene.julia.escape_radius, max_iterations=int(P[20]))
