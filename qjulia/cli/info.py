"""``qjulia info``: what kind of set a scene holds (R(c), dust or connected, bounds) and its settings."""
from __future__ import annotations

from .common import add_scene_args, load_scene

__all__ = ["add_info", "run_info"]


def add_info(sub) -> None:
    p = sub.add_parser("info", help="R(c), dust or connected, bounds, settings")
    add_scene_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(run=run_info)


def run_info(args) -> int:
    import dataclasses
    import json

    from ..fractal.classify import is_dust
    scene = load_scene(args)
    j = scene.julia
    r = j.escape_radius
    info = {
        "c": list(j.c), "slice": j.slice, "escape_radius": r, "slice_radius": j.slice_radius,
        "bounds": [[-j.slice_radius] * 3, [j.slice_radius] * 3],
        "connected": not is_dust(j.c), "iterations": j.iterations, "bailout": j.bailout,
        "render": dataclasses.asdict(scene.render), "mesh": dataclasses.asdict(scene.mesh),
        "print": dataclasses.asdict(scene.print),
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    kind = "connected" if info["connected"] else "dust (totally disconnected: the DE oversteps, safe steps are used)"
    print(f"c            = ({', '.join(f'{x:g}' for x in j.c)})")
    print(f"set          : {kind}")
    print(f"R(c)         = {r:.6g}   slice w0 = {j.slice:g}   slice radius = {j.slice_radius:.6g}")
    b = j.slice_radius
    print(f"bounds       = [{-b:.4g}, {b:.4g}]^3")
    print(f"iterations   = {j.iterations}   bailout = {j.bailout:g}")
    rs = scene.render
    print(f"render       : {rs.width}x{rs.height} ssaa {rs.ssaa}, eps {rs.epsilon}, step {rs.step_scale}, mode {rs.mode}")
    ms = scene.mesh
    print(f"mesh         : resolution {ms.resolution}, level {ms.level}, voxel {2 * b / ms.resolution:.4g}")
    return 0
