"""``qjulia info``: what kind of set a scene holds (R(c), dust or connected, bounds) and its
settings, each line with a short note on what the number means."""
from __future__ import annotations

from .common import add_scene_args, load_scene

__all__ = ["add_info", "run_info"]


def add_info(sub) -> None:
    p = sub.add_parser("info", help="what kind of set the scene holds (connected or dust, size) and its settings",
                       description="Print what kind of Julia set the scene holds and the settings it will be\n"
                                   "rendered and meshed with; each line says what its numbers mean. Reads\n"
                                   "only the scene: nothing is traced.",
                       epilog="examples:\n  qjulia info examples/dust.toml\n"
                              "  qjulia info examples/classic.toml --c random --seed 4 --json\n")
    add_scene_args(p)
    p.add_argument("--json", action="store_true", help="print the same facts as JSON instead of text")
    p.set_defaults(run=run_info)


def _v(x) -> str:
    return ", ".join(f"{a:.3g}" for a in x)


def run_info(args) -> int:
    import dataclasses
    import json
    import math

    from ..fractal.classify import is_dust
    scene = load_scene(args)
    j = scene.julia
    r = j.escape_radius
    info = {
        "c": list(j.c), "slice": j.slice, "escape_radius": r, "slice_radius": j.slice_radius,
        "bounds": [[-j.slice_radius] * 3, [j.slice_radius] * 3],
        "connected": not is_dust(j.c), "iterations": j.iterations, "bailout": j.bailout,
        "camera": dataclasses.asdict(scene.camera),
        "render": dataclasses.asdict(scene.render), "mesh": dataclasses.asdict(scene.mesh),
        "print": dataclasses.asdict(scene.print),
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    im = math.sqrt(sum(x * x for x in j.c[1:]))
    b = j.slice_radius
    if info["connected"]:
        kind = ("connected: Re c + i|Im c| lies inside the Mandelbrot set, so the set is one body "
                "(qjulia cmap shows where c sits)")
    else:
        kind = ("dust: Re c + i|Im c| lies outside the Mandelbrot set, so the set is a cloud of separate "
                "pieces; renders use steps of at most 0.4 x the estimate, meshes keep every piece")
    cam, rs, ms = scene.camera, scene.render, scene.mesh
    dist = ("auto (fitted so the set fills the view with a margin)" if cam.distance == "auto"
            else f"{cam.distance:.4g} scene units from look_at")
    lines = [
        ("c", f"({_v(j.c)})", f"the constant in q <- q^2 + c; the shape depends only on Re c = {j.c[0]:.4g} "
                              f"and |Im c| = {im:.4g}"),
        ("set", kind, None),
        ("R(c)", f"{r:.4g}", "escape radius: every point farther than this from the origin escapes, so the "
                             "set lies inside this ball"),
        ("slice", f"w0 = {j.slice:g}, radius {b:.4g}", "the 3D cut through the 4D set, and the radius of its "
                                                       "bounding ball, sqrt(R^2 - w0^2)"),
        ("bounds", f"[{-b:.4g}, {b:.4g}]^3", "the cube the mesher samples (scene units)"),
        ("iterations", f"{j.iterations}", "more = finer detail and slower; 'auto' picks the fewest that change "
                                          "nothing visible"),
        ("bailout", f"{j.bailout:g}", "escape radius of the distance estimate; larger = more accurate"),
        ("camera", f"distance {dist}", f"looking at ({_v(cam.look_at)}) from direction ({_v(cam.direction)}), "
                                       f"fov {cam.view_fov:.3g} degrees"),
        ("render", f"{rs.width}x{rs.height}, ssaa {rs.ssaa}, {rs.mode}, material {rs.material}, ao {rs.ao}",
         f"hit threshold {rs.epsilon} ('pixel' = half a pixel's footprint), step {rs.step_scale:g} x estimate"),
        ("mesh", f"resolution {ms.resolution}, level {ms.level}, voxel {2 * b / ms.resolution:.4g}",
         "voxel = cube side / resolution; level 'auto' = half a voxel, the thinnest strand's half-thickness"),
        ("print", f"{scene.print.size_mm:g} mm, min thickness {scene.print.min_thickness_mm:g} mm, "
                  f"flat base {'on' if scene.print.flat_base else 'off'}", "the longest side of the solid"),
    ]
    for name, value, note in lines:
        print(f"{name:<11s}: {value}")
        if note:
            print(f"{'':<13s}{note}")
    return 0
