"""The hollow stage (print.hollow_mm): thick cores hollowed with drain holes."""
from __future__ import annotations

import numpy as np

from .. import printprep, repair
from .job import MeshJob
from .types import Printed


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
