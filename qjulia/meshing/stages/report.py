"""The report stage: wall thickness and bed contact of the final mesh, the dust note still
to say, and the vertex colours (:mod:`.colors`)."""
from __future__ import annotations

import numpy as np

from .. import printprep
from .colors import mesh_colors
from .job import MeshJob
from .types import Printed, Solid, dust_warning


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


#: recommend --flat-base when the bed contact is below this share of the xy footprint
MIN_CONTACT_SHARE = 0.02


def print_reports(vm: np.ndarray, f: np.ndarray, pr, *, every: bool = False,
                  warnings: list | None = None) -> tuple[dict, dict, np.ndarray | None]:
    """The reports on a final millimetre mesh vm (V, 3) float64, f (F, 3) int32 outward:
    (wall thickness report (:func:`printprep.thickness_survey`: exact under its
    exact_below_mm, the minimum and the thin shares always, a figure over it sampled within
    its range_mm; with min_at_mm, the thinnest chord's vertex (3,) mm, for its index), bed
    contact (:func:`printprep.bed_contact`), the (V,) thickness mm of every vertex when every
    chord was measured in full (every=True, or a small mesh) else None). pr: the scene's
    PrintSettings. A bed contact under MIN_CONTACT_SHARE of the footprint (without a flat
    base) appends a warning to warnings."""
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
