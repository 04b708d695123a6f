"""What flows between the stages (:mod:`qjulia.meshing.stages`): the Goal (what the
simplify stage and a bricked job resolve), Sampled (sample ->
extract), Blocks (extract -> weld), RawMesh (weld -> clean), Pieces (a brick's clean), Solid (clean .. simplify ->
finish, and what a bricked job hands on), Printed (scale -> hollow -> gate -> report), and
the dust note two stages write.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...scene import Scene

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
class Sampled:
    """The sample stage's output: the sparse field (qjulia.meshing.sampling.SparseField) or
    the dense grid values ((n+1)^3 float32), and stats (de_evals, active_blocks, ...);
    outgoing (K,) int64: a flood from seeds (a brick's), the sorted sub-block keys outside its
    box that it reached (empty: none, always so with no box); None: no seeds were given (the
    in-process flood from the seed lines, or the dense grid)."""
    sparse: object | None
    dense: np.ndarray | None
    stats: dict
    outgoing: np.ndarray | None = None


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
class Pieces:
    """A brick's clean stage (:func:`qjulia.meshing.stages.clean.pieces`): the mesh without
    its degenerate faces and unused vertices, its components labelled but not chosen (a
    bricked job chooses them at the stitch, over every brick). vertices (V, 3) float64 scene
    units, faces (F, 3) int32, source (V,) int64 the input vertex of each vertex, piece (F,)
    int32 the component of each face (0 .. C-1), piece_faces (C,) int64 / piece_area2 /
    piece_vol6 (C,) float64 their face counts, twice their areas and six times their signed
    volumes (scene units), degenerate: the faces dropped, noncap: the raw vertices off the
    grid's outer cap layer (none: the level encloses the whole box)."""
    vertices: np.ndarray
    faces: np.ndarray
    source: np.ndarray
    piece: np.ndarray
    piece_faces: np.ndarray
    piece_area2: np.ndarray
    piece_vol6: np.ndarray
    degenerate: int
    noncap: int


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
