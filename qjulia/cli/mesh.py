"""``qjulia mesh``: argparse and the run function; the work is in :mod:`qjulia.meshing.pipeline`."""
from __future__ import annotations

from .common import SIMPLIFIERS, UsageError, add_quiet, add_scene_args, load_scene, parse_size, progress_for, say_auto, scene_default

__all__ = ["add_mesh", "run_mesh", "estimate_memory_gb"]


MESH_EPILOG = """examples:
  qjulia mesh examples/classic.toml -o classic.3mf
  qjulia mesh examples/classic.toml -o classic60.3mf --size-mm 60 --min-thickness-mm 0.8 \\
              --max-error 0.05mm --validate
  qjulia mesh examples/classic.toml -o stands.3mf --size-mm 60 --flat-base
  qjulia mesh examples/crane.toml -o crane.glb --colors --resolution 384
"""


def add_mesh(sub) -> None:
    p = sub.add_parser("mesh", help="export a watertight printable mesh (STL, GLB, 3MF, PLY, OBJ)",
                       description="Mesh the surface the renderer shows into a closed, printable solid,\n"
                                   "scaled to millimetres with its lowest point on the bed (z = 0). A JSON\n"
                                   "sidecar OUT.json records the scene, stats and versions.",
                       epilog=MESH_EPILOG)
    add_scene_args(p)
    p.add_argument("-o", "--output", required=True, help="output mesh; the format follows the extension")
    p.add_argument("--resolution", type=int, metavar="N",
                   help="grid cells along the longest side (finer detail, ~N^2 time and memory) "
                        + scene_default("mesh.resolution"))
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target-faces", type=int, metavar="F",
                   help="simplify to about F faces " + scene_default("mesh.target_faces"))
    g.add_argument("--max-error", metavar="E",
                   help="simplify while staying within E voxels, or E mm with a suffix: 0.1mm, measured "
                        "both ways (default: the scene's mesh.max_error, else print.tolerance_mm)")
    g.add_argument("--no-simplify", action="store_true", help="export the marching-cubes mesh as is")
    p.add_argument("--simplifier", choices=SIMPLIFIERS,
                   help="simplification engine: qem (qjulia's manifold-safe quadric collapse) or pymeshlab "
                        "(the reference, slower) " + scene_default("mesh.simplifier"))
    p.add_argument("--manifold-gate", action="store_true", default=None,
                   help="also check the exported mesh with manifold3d (the validity predicate always runs) "
                        + scene_default("mesh.manifold_gate"))
    p.add_argument("--dense", action="store_true", help="sample the dense grid (the slow reference path)")
    p.add_argument("--colors", nargs="?", const="trap", choices=("trap", "iterations"),
                   help="vertex colours from the render palette, by orbit trap (the bare flag) or escape "
                        "iterations; GLB and PLY keep them (default: none)")
    p.add_argument("--level", type=float, metavar="L",
                   help="distance-estimate iso-level in scene units (half the thinnest strand) "
                        "(default: the scene's mesh.level; auto = half a voxel)")
    p.add_argument("--bounds", type=float, metavar="B",
                   help="half-size of the meshed cube in scene units (default: the scene's mesh.bounds; "
                        "auto = the escape ball)")
    p.add_argument("--size-mm", type=float, metavar="S", help="longest side of the print, mm "
                   + scene_default("print.size_mm"))
    p.add_argument("--min-thickness-mm", type=float, metavar="T",
                   help="raise the level so every strand is at least T mm thick "
                        + scene_default("print.min_thickness_mm"))
    p.add_argument("--flat-base", action="store_true", default=None,
                   help="cut a flat bottom so the print stands " + scene_default("print.flat_base"))
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="refuse jobs whose estimated peak memory exceeds this many GB")
    p.add_argument("--json", help="also write the mesh stats to this JSON file (default: none)")
    p.add_argument("--validate", action="store_true", help="check the mesh against the tracer after export")
    p.add_argument("--views", type=int, default=14, help="orbit views for --validate")
    p.add_argument("--validate-size", default="512x512", help="image size WxH for --validate")
    add_quiet(p)
    p.set_defaults(run=run_mesh)


def estimate_memory_gb(resolution: int, dense: bool) -> float:
    """Rough peak memory: dense float32 grid plus MC output; sparse ~ surface-proportional."""
    n = resolution + 1
    if dense:
        return 4.0 * n ** 3 * 2.2 / 1e9 + 0.3
    return 2.2 * (resolution / 1024) ** 2 + 0.3


def run_mesh(args) -> int:
    import dataclasses
    from ..meshing.pipeline import mesh, output_paths
    from ..meshing.repair import MeshError
    scene = load_scene(args)
    out, _, _ = output_paths(args.output, args.json)   # the mesh, its sidecar and --json: before any work
    if args.validate:   # everything --validate needs, before the meshing it would throw away
        from ..validate.raster import ValidationSetupError, check_setup
        w, h = parse_size(args.validate_size, "--validate-size", 8, 8192)
        if not 1 <= args.views <= 1000:
            raise UsageError("--views: must be in [1, 1000]")
        try:
            check_setup()
        except ValidationSetupError as e:
            raise UsageError(f"--validate: {e}") from None
    mkw = {}
    if args.resolution is not None:
        mkw["resolution"] = args.resolution
    if args.level is not None:
        mkw["level"] = args.level
    if args.bounds is not None:
        mkw["bounds"] = args.bounds
    if args.simplifier is not None:
        mkw["simplifier"] = args.simplifier
    if args.manifold_gate:
        mkw["manifold_gate"] = True
    if mkw:
        scene = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, **mkw))
    pkw = {}
    if args.size_mm is not None:
        pkw["size_mm"] = args.size_mm
    if args.min_thickness_mm is not None:
        pkw["min_thickness_mm"] = args.min_thickness_mm
    if args.flat_base:
        pkw["flat_base"] = True
    if pkw:
        scene = dataclasses.replace(scene, print=dataclasses.replace(scene.print, **pkw))
    if args.target_faces is not None and args.target_faces < 4:
        raise UsageError("--target-faces: must be >= 4")
    max_error = max_error_mm = None
    if args.max_error is not None:
        text = args.max_error.strip().lower()
        try:
            val = float(text[:-2] if text.endswith("mm") else text)
        except ValueError:
            raise UsageError(f"--max-error: expected a number of voxels or e.g. 0.1mm, got {args.max_error!r}") from None
        if not (val > 0 and val < float("inf")):
            raise UsageError("--max-error: must be > 0")
        if text.endswith("mm"):
            max_error_mm = val
        else:
            max_error = val
    est = estimate_memory_gb(scene.mesh.resolution, args.dense)
    if est > args.max_memory_gb:
        raise UsageError(f"resolution {scene.mesh.resolution}{' (dense)' if args.dense else ''} needs about "
                         f"{est:.1f} GB, over the {args.max_memory_gb:g} GB budget; raise --max-memory-gb "
                         f"to run it anyway")
    with progress_for(args, "mesh") as progress:
        try:
            res = mesh(scene, dense=args.dense, target_faces=args.target_faces, max_error=max_error,
                       max_error_mm=max_error_mm,
                       simplify=not args.no_simplify, colors=args.colors, progress=progress)
        except MeshError as e:
            raise UsageError(str(e)) from None
        if args.validate:
            from ..march.framing import frame_scene
            from ..validate.report import validate_mesh
            progress.phase("validate", total=args.views, unit="view")
            framed, _ = frame_scene(scene, w, h, iterations=res.stats["iterations"])   # the render's scene view
            rep, _ = validate_mesh(framed, res.to_scene(res.vertices), res.faces, level=res.level, voxel=res.voxel,
                                   iterations=res.stats["iterations"], views=args.views, size=(w, h),
                                   raw_vertices=res.raw_vertices if res.stats["simplified"] else None)
            res.stats["validation"] = {**rep.summary, "vertex_level_error": rep.vertex_level_error,
                                       "views": len(rep.views), "size": [w, h]}
        res.save(out, json=args.json, progress=progress)
    s = res.stats
    say_auto(s)
    simp = ""
    if s["simplified"] and "hausdorff_mm" in s:
        simp = (f" (of {s['faces_raw']}, within {s['hausdorff_mm'][0]:.3g} / {s['hausdorff_mm'][1]:.3g} mm "
                f"of the raw mesh)")
    elif s["simplified"]:
        simp = f" (of {s['faces_raw']})"
    print(f"wrote {out}: {s['faces']} faces{simp}, genus {s['genus']}, volume {s['volume']:.1f} mm^3, "
          f"{s['elapsed_s'] + s['phase_s']['write']:.2f}s, {100 * s['eval_fraction']:.1f}% of dense evaluations")
    if args.validate:
        v = s["validation"]
        print(f"validation: min IoU {v['min_iou']:.4f}, worst median depth {v['max_depth_median']:.2f} vox, "
              f"worst p95 {v['max_depth_p95']:.2f} vox: {'PASS' if v['passed'] else 'FAIL ' + ', '.join(v['views_failed'])}")
    return 0
